"""`sculpt bench shapes`: its summary figures from per-trial rows, its options, and its JSON line."""

import json

import numpy as np
import pytest

from bench.bench_shapes import SHAPES, summarize_rows
from bench.harness import BenchResult
from pipeline.cli.main import main


def _row(shape, source, seed, placed, final, pieces=1):
    return {"shape": shape, "source": source, "seed": seed, "placed_mm": placed, "final_mm": final,
            "gain_pct": 100 * (1 - final / placed), "pieces_n": pieces, "actions_n": 3, "trial_s": 1.0}


def test_summary_counts_improved_shapes_per_seed_and_takes_medians():
    rows = []
    for i, shape in enumerate(SHAPES):
        for seed in (0, 1):
            # oracle: every shape 30% closer; pipeline: the first five shapes 10% closer at seed 0,
            # the first three at seed 1, the others 2% (under the 5% that counts)
            rows.append(_row(shape, "oracle", seed, 5.0, 3.5, pieces=1 if shape != "X" or seed == 0 else 3))
            better = i < (5 if seed == 0 else 3)
            rows.append(_row(shape, "pipeline", seed, 5.0, 4.5 if better else 4.9))
    out = summarize_rows(rows, [0, 1])
    assert out["oracle_improved_n"] == 8 and out["pipeline_improved_n"] == 4.0  # (5 + 3) / 2
    assert out["oracle_gain_median_pct"] == pytest.approx(30.0)
    gains = sorted([10.0] * 3 + [6.0] * 2 + [2.0] * 3)  # seed-mean gains per shape
    assert out["pipeline_gain_median_pct"] == pytest.approx(float(np.median(gains)))
    assert out["x_pieces_oracle_n"] == 2.0 and out["x_pieces_pipeline_n"] == 1.0
    ratios = sorted([4.5 / 3.5] * 3 + [4.7 / 3.5] * 2 + [4.9 / 3.5] * 3)
    assert out["pipeline_to_oracle_final_pct"] == pytest.approx(100 * float(np.median(ratios)))
    assert "pipeline_model_to_rule_final_pct" not in out  # no rule-only pipeline rows


def test_summary_gives_the_models_worth_against_the_rules():
    """pipeline_model_to_rule_final_pct: the pipeline with its learned models over the pipeline with the
    geometric rules, end distance on the median shape (below 100: the models help)."""
    rows = []
    for i, shape in enumerate(SHAPES):
        rows.append(_row(shape, "pipeline", 0, 5.0, 4.0 if i < 6 else 5.0))
        rows.append(_row(shape, "pipeline_rule", 0, 5.0, 4.5))
    out = summarize_rows(rows, [0])
    assert out["pipeline_rule_improved_n"] == 8 and out["pipeline_improved_n"] == 6
    ratios = sorted([4.0 / 4.5] * 6 + [5.0 / 4.5] * 2)
    assert out["pipeline_model_to_rule_final_pct"] == pytest.approx(100 * float(np.median(ratios)))


def test_summary_gives_the_sub_goal_reach_of_each_sources_actions():
    """<source>_reach_<who>_*: over all shapes, the share of a source's actions that brought their cluster
    closer to the reasoner's sub-goal and the median relative fall of that distance."""
    def rec(src, moved, closer):
        return {"source": src, "function": "lengthen", "moved": moved, "closer_pct": closer,
                "extent_before_mm": [10.0] * 3,
                "extent_goal_mm": [20.0, 10.0, 10.0], "extent_after_mm": [11.0, 9.0, 12.0]}

    rows = []
    for i, shape in enumerate(SHAPES):
        r = _row(shape, "pipeline", 0, 5.0, 4.5)
        r["reach"] = [rec("action model", i < 2, 5.0 if i < 2 else -4.0), rec("press rule", True, 30.0)]
        rows.append(r)
        rule = _row(shape, "pipeline_rule", 0, 5.0, 4.5)
        rule["reach"] = [rec("grasp rule", i < 4, 2.0 if i < 4 else -1.0)]
        rows.append(rule)
    out = summarize_rows(rows, [0])
    assert out["pipeline_reach_model_grasp_n"] == 8 and out["pipeline_reach_model_grasp_moved_pct"] == 25.0
    assert out["pipeline_reach_model_grasp_closer_median_pct"] == -4.0
    assert out["pipeline_reach_rule_press_moved_pct"] == 100.0 and "pipeline_reach_rule_grasp_n" not in out
    assert out["pipeline_rule_reach_rule_grasp_moved_pct"] == 50.0
    assert out["pipeline_rule_reach_rule_grasp_closer_median_pct"] == pytest.approx(0.5)


def test_summary_gives_the_effect_models_fidelity_over_the_pipelines_judged_actions():
    rows = []
    for i, shape in enumerate(SHAPES):
        r = _row(shape, "pipeline", 0, 5.0, 4.5)
        # two judged actions a shape: one truly closer, and one truly farther on the last two shapes
        r.update(effect_predicted_mm=[-0.2, -0.1], effect_true_mm=[-0.3, 0.1 if i >= 6 else -0.1])
        rows.append(r)
    rows.append(_row("X", "oracle", 0, 5.0, 4.0))  # the oracle's actions are not the effect model's
    out = summarize_rows(rows, [0])
    assert out["pipeline_effect_judged_n"] == 16
    assert out["pipeline_effect_closer_pct"] == pytest.approx(100 * 14 / 16)
    assert out["pipeline_effect_predicted_mean_mm"] == pytest.approx(-0.15)
    assert out["pipeline_effect_true_mean_mm"] == pytest.approx((8 * -0.3 + 6 * -0.1 + 2 * 0.1) / 16)
    assert "pipeline_effect_judged_n" not in summarize_rows([_row("X", "pipeline", 0, 5.0, 4.5)], [0])


def test_judged_prediction_is_the_made_candidates_predicted_change():
    from bench.bench_shapes import judged_prediction

    action = {"effect_model": [{"before_mm": 4.0, "after_mm": 3.9}, {"before_mm": 4.0, "after_mm": 3.7}]}
    assert judged_prediction(action) == pytest.approx(-0.3)
    assert judged_prediction({"kind": "press"}) is None
    assert judged_prediction({"effect_model": "not used: the clay is in 3 pieces"}) is None


def test_figures_end_with_their_unit():
    res = BenchResult("shapes", "ci")
    for name in ("x_oracle_pieces_n", "oracle_gain_median_pct", "x_oracle_final_mm"):
        res.add(name, 1.0)
    with pytest.raises(ValueError, match="must end with a unit"):
        res.add("x_oracle_pieces", 1.0)
    line = json.loads(res.json_line())
    assert line["bench"] == "shapes" and line["figures"]["x_oracle_pieces_n"]["median"] == 1.0


def test_bench_options_belong_to_the_benchmarks_that_take_them(capsys):
    assert main(["bench", "world", "--seeds", "0,1"]) == 2
    err = capsys.readouterr().err
    assert "--seeds is an option of: shapes" in err and "field 'seeds'" in err
    assert main(["bench", "shapes", "--seeds", "0-x"]) == 2
    assert "field 'seeds'" in capsys.readouterr().err
    assert main(["bench", "shapes", "--workers", "0"]) == 2


@pytest.mark.slow
def test_bench_shapes_runs_one_shape_end_to_end(tmp_path):
    """The whole bench on 'line' at ci: both sculptors, measured on replayed particles (a few minutes)."""
    from bench.bench_shapes import run

    res = run(preset="ci", seeds=[0], work=tmp_path / "work", workers=1, shapes=("line",))
    figs = res.to_json()["figures"]
    for source in ("pipeline", "oracle"):
        assert figs[f"line_{source}_pieces_n"]["median"] == 1
        assert 0 < figs[f"line_{source}_final_mm"]["median"] < 10
        assert f"{source}_improved_n" in figs and f"{source}_trial_s" in figs
    # a second run reuses the finished trials (resumable work folder)
    again = run(preset="ci", seeds=[0], work=tmp_path / "work", workers=1, shapes=("line",))
    assert again.to_json()["figures"]["line_oracle_final_mm"] == figs["line_oracle_final_mm"]
    assert res.notes["trials_reused_n"] == 0 and again.notes["trials_reused_n"] == 3  # its batch_s is not theirs
    assert figs["line_pipeline_rule_pieces_n"]["median"] == 1 and "pipeline_model_to_rule_final_pct" in figs


def test_summary_gives_the_least_gains_the_bumpiness_drops_and_the_pieces_a_viewer_sees():
    """<source>_gain_min_pct and _stacked_gain_min_pct (over column, chair, pottery); the median top-view
    bumpiness drop over the flat shapes and side-view drop over the stacked ones; the X's pieces as its
    picture shows them beside those the simulator couples."""
    from bench.bench_shapes import FLAT, STACKED

    rows = []
    for i, shape in enumerate(SHAPES):
        for seed in (0, 1):
            r = _row(shape, "oracle", seed, 5.0, 4.0 - 0.1 * i)
            r.update(top_bump_drop_pct=10.0 * i + seed, side_bump_drop_pct=5.0 * i, coupled_pieces_n=1)
            if shape == "X":
                r["pieces_n"] = 3 if seed == 0 else 1  # the top view shows gaps the coupling link bridges
            rows.append(r)
    out = summarize_rows(rows, [0, 1])
    gains = {sh: 100 * (1 - (4.0 - 0.1 * i) / 5.0) for i, sh in enumerate(SHAPES)}
    assert out["oracle_gain_min_pct"] == pytest.approx(min(gains.values()))
    assert out["oracle_stacked_gain_min_pct"] == pytest.approx(min(gains[s] for s in STACKED))
    top = [10.0 * SHAPES.index(s) + 0.5 for s in FLAT]
    side = [5.0 * SHAPES.index(s) for s in STACKED]
    assert out["oracle_top_bump_drop_median_pct"] == pytest.approx(float(np.median(top)))
    assert out["oracle_side_bump_drop_median_pct"] == pytest.approx(float(np.median(side)))
    assert out["x_pieces_oracle_n"] == 2.0 and out["x_coupled_pieces_oracle_n"] == 1.0
