"""Closed-loop sub-goal reach read from a trial directory: the cluster's distance to the reasoner's sub-goal
before and after each refinement action, whose action it was, and the extents along the modification's axes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.action_model.reach import modification_axes, source_of, summarize_reach, trial_reach
from pipeline.common.errors import InputError
from pipeline.geometry.distances import chamfer
from pipeline.geometry.modify import Modification, apply_modification

LENGTHEN = {"cluster": 1, "function": "lengthen", "direction": [1.0, 0.0, 0.0], "weight": 1.0}


def _clusters(rng) -> np.ndarray:
    """Three 64-point clusters, boxes 10 x 10 x 8 mm, side by side along y."""
    box = rng.uniform([-0.005, -0.005, 0.0], [0.005, 0.005, 0.008], size=(3, 64, 3))
    box[:, :, 1] += np.array([-0.02, 0.0, 0.02])[:, None]
    return box


def _step(root: Path, index: int, action: dict, clusters: np.ndarray, from_previous=None) -> None:
    d = root / "steps" / f"{index:04d}"
    d.mkdir(parents=True)
    (d / "action.json").write_text(json.dumps(action))
    arrays = {"clusters": clusters, "clusters_llm": clusters[:, :8], "centroids": clusters.mean(1),
              "clay": clusters.reshape(-1, 3), "labels": np.repeat(np.arange(len(clusters)), clusters.shape[1])}
    if from_previous is not None:
        arrays["from_previous"] = np.asarray(from_previous)
    np.savez(d / "clusters.npz", **arrays)
    (d / ".complete").write_text("")


def _trial(tmp_path: Path, after: np.ndarray, from_previous=None, chosen_by="action model (checked: ...)",
           mod: dict = LENGTHEN) -> tuple[Path, np.ndarray, np.ndarray]:
    """A trial whose step 1 acts on ``mod`` from step 0's clusters and leaves ``after`` (step 1's clusters)."""
    root = tmp_path / "trial"
    root.mkdir()
    (root / "trial.json").write_text(json.dumps({"prompt": "X", "source": "pipeline", "status": "done"}))
    before = _clusters(np.random.default_rng(0))
    _step(root, 0, {"kind": "place"}, before)
    _step(root, 1, {"kind": "grasp", "modification": mod, "chosen_by": chosen_by}, after, from_previous)
    m = Modification.from_record(mod)
    goal = apply_modification(before, m)[m.cluster]
    now = m.cluster if from_previous is None else int(np.asarray(from_previous)[m.cluster])
    event = {"kind": "refine", "iteration": 0, "outcome": "grasp", "step": 1, "cluster": m.cluster,
             "cd_to_subgoal_before": float(chamfer(before[m.cluster], goal)),
             "cd_to_subgoal_after": float(chamfer(after[now], goal))}
    (root / "events.jsonl").write_text(json.dumps({"kind": "refine", "outcome": "done", "iteration": 1}) + "\n"
                                       + json.dumps(event) + "\n")
    return root, before, goal


def test_an_action_that_makes_its_subgoal_moved_all_the_way(tmp_path):
    before = _clusters(np.random.default_rng(0))
    after = before.copy()
    after[1] = apply_modification(before, Modification.from_record(LENGTHEN))[1]
    root, _, _ = _trial(tmp_path, after)
    (r,) = trial_reach(root)
    assert r["moved"] and r["closer_pct"] == pytest.approx(100.0)
    assert r["source"] == "action model" and r["function"] == "lengthen" and r["kind"] == "grasp"
    # lengthen w=1 doubles the extent along its direction and keeps the other two
    asked = np.array(r["extent_goal_mm"]) / np.array(r["extent_before_mm"])
    assert asked == pytest.approx([2.0, 1.0, 1.0], rel=1e-6)
    assert r["extent_after_mm"] == pytest.approx(r["extent_goal_mm"])


def test_an_action_that_changes_nothing_did_not_move(tmp_path):
    before = _clusters(np.random.default_rng(0))
    root, _, _ = _trial(tmp_path, before.copy())
    (r,) = trial_reach(root)
    assert not r["moved"] and r["closer_pct"] == pytest.approx(0.0)
    assert r["extent_after_mm"] == pytest.approx(r["extent_before_mm"])


def test_the_after_cluster_is_found_through_the_warm_started_permutation(tmp_path):
    before = _clusters(np.random.default_rng(0))
    made = before.copy()
    made[1] = apply_modification(before, Modification.from_record(LENGTHEN))[1]
    perm = [2, 0, 1]  # previous cluster k is now cluster perm[k]
    after = np.empty_like(made)
    for k, now in enumerate(perm):
        after[now] = made[k]
    root, _, _ = _trial(tmp_path, after, from_previous=perm)
    (r,) = trial_reach(root)
    assert r["extent_after_mm"] == pytest.approx(r["extent_goal_mm"]) and r["moved"]


def test_axes_are_the_ones_each_modification_acts_on():
    for fn, d, acted in (("lengthen", (0, 1, 0), (0, 1, 0)), ("shorten", (1, 1, 0), (2 ** -0.5, 2 ** -0.5, 0)),
                         ("thin", (1, 0, 0), (0, 1, 0)), ("flatten", (0, 0, -1), (0, 0, 1))):
        axes = modification_axes(Modification(0, fn, d, 0.5))
        assert axes @ axes.T == pytest.approx(np.eye(3), abs=1e-12)
        assert abs(float(axes[0] @ np.array(acted))) == pytest.approx(1.0)
    assert modification_axes(Modification(0, "lengthen", (0, 0, 1), 0.5))[0] == pytest.approx([0, 0, 1])


def test_sources_are_named_by_who_chose_the_action():
    assert source_of("grasp rule, widened to the clay the plates sweep (checked: x)") == "grasp rule"
    assert source_of("action model (checked: pipeline.subgoal.grasp_check)") == "action model"
    assert source_of("press rule, pad turned 90 degrees, 3 mm deeper (pipeline.subgoal.press_rule)") == "press rule"
    assert source_of("press model") == "press model"
    assert source_of("a teleoperator (by hand)") == "a teleoperator"
    assert source_of(None) == "unknown"


def test_summary_groups_by_source_with_medians():
    rec = lambda src, moved, closer, made: {"source": src, "moved": moved, "closer_pct": closer,  # noqa: E731
                                             "function": "flatten" if src == "press rule" else "lengthen",
                                             "extent_before_mm": [10.0, 10.0, 10.0],
                                             "extent_goal_mm": [20.0, 10.0, 10.0],
                                             "extent_after_mm": [made, 8.0, 13.0]}
    s = summarize_reach([rec("grasp rule", True, 10.0, 12.0), rec("grasp rule", False, -5.0, 11.0),
                         rec("grasp rule", False, -7.0, 10.0), rec("press rule", True, 30.0, 10.0)])
    g = s["grasp rule"]
    assert g["n"] == 3 and g["moved_pct"] == pytest.approx(100 / 3) and g["closer_median_pct"] == -5.0
    e = g["by_function"]["lengthen"]
    assert e["n"] == 3 and e["asked_axis_pct"] == pytest.approx(100.0) and e["made_axis_pct"] == pytest.approx(10.0)
    assert e["made_across_pct"] == pytest.approx(-20.0) and e["made_third_pct"] == pytest.approx(30.0)
    assert s["all"]["n"] == 4 and s["press rule"]["moved_pct"] == 100.0
    assert set(s["all"]["by_function"]) == {"lengthen", "flatten"}
    assert summarize_reach([]) == {}


def test_an_event_naming_a_step_the_trial_lacks_is_an_error_naming_the_file(tmp_path):
    before = _clusters(np.random.default_rng(0))
    root, _, _ = _trial(tmp_path, before.copy())
    with open(root / "events.jsonl", "a") as f:
        f.write(json.dumps({"kind": "refine", "outcome": "grasp", "step": 7, "cd_to_subgoal_before": 0.003,
                            "cd_to_subgoal_after": 0.002}) + "\n")
    with pytest.raises(InputError) as e:
        trial_reach(root)
    assert "events.jsonl" in str(e.value) and "7" in str(e.value)


def test_search_candidates_cover_the_directions_and_widths_inside_the_bounds():
    from pipeline.action_model.reach_search import SearchConfig, grasp_candidates, press_candidates
    from pipeline.world.base import ACTION_BOUNDS, ACTION_KEYS, PRESS_BOUNDS, PRESS_KEYS

    cluster = _clusters(np.random.default_rng(1))[1] * np.array([2.0, 1.0, 1.0])  # 20 x 10 x 8 mm
    cfg = SearchConfig(turns=4, d_fractions=(0.5, 0.9))
    grasps = grasp_candidates(cluster, {"z_min": 0.002, "d_max": 0.08}, cfg)
    assert len(grasps) == 4 * 2 * 2  # turns x fractions x (centroid height, lowest grasp)
    for g in grasps:
        for k in ACTION_KEYS:
            assert ACTION_BOUNDS[k][0] <= getattr(g, k) <= ACTION_BOUNDS[k][1]
        assert g.z >= 0.002
    along_x = [g.d for g in grasps if abs(g.rz) < 1e-9]
    across = [g.d for g in grasps if abs(abs(g.rz) - np.pi / 2) < 1e-9]
    assert max(along_x) > 1.6 * max(across)  # the cluster is twice as long along x as across it
    assert len({round(g.rz, 6) for g in grasps}) == 4
    goal = cluster.copy()
    goal[:, 2] *= 0.5
    presses = press_candidates(cluster, goal, cfg)
    assert len(presses) == cfg.press_turns * len(cfg.press_depths)
    for p in presses:
        for k in PRESS_KEYS:
            assert PRESS_BOUNDS[k][0] <= getattr(p, k) <= PRESS_BOUNDS[k][1]
    top = float(np.clip(np.quantile(goal[:, 2], 0.95), *PRESS_BOUNDS["z"]))  # the sub-goal's top, depth 0
    assert any(abs(p.z - top) < 1e-9 for p in presses)


def test_search_summary_by_function():
    from pipeline.action_model.reach_search import summarize_search

    def rec(fn, before, recorded, best_g, best_p, closer):
        return {"function": fn, "before_mm": before, "recorded_after_mm": recorded, "best_after_mm": min(best_g, best_p),
                "best_closer_pct": 100 * (1 - min(best_g, best_p) / before), "best_grasp_after_mm": best_g,
                "best_press_after_mm": best_p, "candidates_closer_pct": closer, "recorded_matches": True}

    s = summarize_search([rec("lengthen", 4.0, 4.2, 4.1, 4.5, 0.0), rec("lengthen", 4.0, 4.1, 3.0, 4.4, 10.0),
                          rec("flatten", 5.0, 3.5, 5.1, 3.0, 40.0)])
    assert s["lengthen"]["n"] == 2 and s["lengthen"]["recorded_moved_pct"] == 0.0
    assert s["lengthen"]["any_moved_pct"] == 50.0 and s["lengthen"]["grasp_any_moved_pct"] == 50.0
    assert s["lengthen"]["best_closer_median_pct"] == pytest.approx((-2.5 + 25.0) / 2)
    assert s["flatten"]["press_any_moved_pct"] == 100.0 and s["flatten"]["grasp_any_moved_pct"] == 0.0
    assert s["all"]["n"] == 3 and s["all"]["recorded_matches_pct"] == 100.0


def test_sources_are_summarised_beside_the_recorded_actions_and_tabled():
    from pipeline.action_model.reach_report import reach_markdown
    from pipeline.action_model.reach_search import summarize_search

    def rec(before, recorded, rule, rnd):  # the grid off: no best candidate
        return {"function": "flatten", "before_mm": before, "recorded_after_mm": recorded, "best_after_mm": None,
                "best_closer_pct": None, "best_grasp_after_mm": None, "best_press_after_mm": None,
                "candidates_closer_pct": None, "recorded_matches": True, "other_weights": [],
                "sources": [{"name": "press rule", "closer_pct": 100 * (1 - rule / before)},
                            {"name": "random", "closer_pct": 100 * (1 - rnd / before)}]}

    s = summarize_search([rec(4.0, 3.0, 2.0, 4.4), rec(5.0, 4.0, 4.0, 5.0)])["flatten"]
    assert s["any_moved_pct"] is None and s["best_closer_median_pct"] is None
    src = s["sources"]
    assert src["recorded"] == {"n": 2, "moved_pct": 100.0, "closer_median_pct": pytest.approx((25.0 + 20.0) / 2)}
    assert src["press rule"]["closer_median_pct"] == pytest.approx((50.0 + 20.0) / 2)
    assert src["random"]["moved_pct"] == 0.0  # 10% farther, and no change
    md = reach_markdown({"summary": {}, "search": {"flatten": s}})
    assert "| flatten | press rule | 2 | 100.0% | 35.0% |" in md and "| flatten | random | 2 | 0.0% |" in md
    assert "best single action" not in md and "n/a" not in md  # the grid was off: no grid table
    # the rule against the trials' sources paired step by step (Random, drawn per step, is not paired)
    assert [(x["a"], x["b"]) for x in s["paired"]] == []  # one pairable source: nothing to pair


def test_sources_are_compared_step_by_step():
    from scipy.stats import wilcoxon

    from pipeline.action_model.reach_search import paired_sources

    a = [30.0, 40.0, 10.0, 25.0, 50.0, 35.0]
    b = [20.0, 41.0, 5.0, 25.0, 30.0, 30.0]
    recs = [{"sources": [{"name": "model A", "closer_pct": x}, {"name": "press rule", "closer_pct": y},
                         {"name": "random", "closer_pct": -5.0}]} for x, y in zip(a, b)]
    (pair,) = paired_sources(recs)
    d = [x - y for x, y in zip(a, b)]
    assert (pair["a"], pair["b"], pair["n"]) == ("model A", "press rule", 6)
    assert pair["median_diff_pp"] == pytest.approx(sorted(d)[2] / 2 + sorted(d)[3] / 2)
    assert pair["a_better_pct"] == pytest.approx(100 * 4 / 6)
    assert pair["wilcoxon_p"] == pytest.approx(wilcoxon(d).pvalue)
    same = [{"sources": [{"name": "A", "closer_pct": 1.0}, {"name": "B", "closer_pct": 1.0}]}] * 3
    assert paired_sources(same)[0]["wilcoxon_p"] is None  # no difference to test


def test_cli_reach_writes_the_report(tmp_path, capsys):
    from pipeline.cli.main import main

    before = _clusters(np.random.default_rng(0))
    after = before.copy()
    after[1] = apply_modification(before, Modification.from_record(LENGTHEN))[1]
    root, _, _ = _trial(tmp_path, after)
    assert main(["train", "reach", str(root), "--out", str(tmp_path / "out")]) == 0
    printed = json.loads(capsys.readouterr().out)
    report = json.loads((tmp_path / "out" / "reach.json").read_text())
    assert printed["summary"]["action model"]["moved_pct"] == 100.0 == report["summary"]["all"]["moved_pct"]
    assert report["records"][0]["step"] == 1 and "search" not in report
    md = (tmp_path / "out" / "reach.md").read_text()
    assert "| action model | 1 | 100.0% | 100.0% |" in md and "| action model | lengthen | 1 | +100.0% |" in md
    assert main(["train", "reach", str(tmp_path), "--out", str(tmp_path / "out2")]) == 2  # not a trial


def test_search_refuses_a_trial_missing_a_step_it_must_replay(tmp_path):
    import shutil

    from pipeline.action_model.reach_search import SearchConfig, search_trial

    before = _clusters(np.random.default_rng(0))
    root, _, _ = _trial(tmp_path, before.copy())
    shutil.rmtree(root / "steps" / "0000")
    with pytest.raises(InputError) as e:
        search_trial(root, SearchConfig())
    assert "no finished step 0 to replay" in str(e.value) and "steps" in str(e.value)
