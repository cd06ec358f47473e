"""The step mix of the collection (small grasps, presses), per-primitive models and Table 1 rows, and the
change-distribution report (`sculpt train changes`)."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import torch

from pipeline.action_model import grasp_data as gd
from pipeline.action_model.changes import ChangesConfig, compare, overlap, quantiles, trial_requests, within
from pipeline.action_model.evaluate import GoalCase, press_from_normalized, uses_press
from pipeline.action_model.toy import toy_dataset
from pipeline.cli.main import main
from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng
from pipeline.world.base import ACTION_BOUNDS, PRESS_BOUNDS, Grasp
from repo_paths import TESTS_DATA

MIX = TESTS_DATA / "action_mix_sample"  # 32 tuples at ci: 30% small grasps, 40% presses (collect.json)


def test_default_mix_draws_nothing_so_earlier_collections_reproduce():
    cfg = gd.CollectConfig()
    a, b = make_rng(0, "x"), make_rng(0, "x")
    assert [gd.step_kind(cfg, a, True) for _ in range(20)] == ["large"] * 20
    assert a.random() == b.random()  # the stream was not touched


def test_step_kinds_follow_the_shares():
    cfg = gd.CollectConfig(small_grasp_share=0.3, press_share=0.5)
    rng = make_rng(0, "kinds")
    kinds = [gd.step_kind(cfg, rng, True) for _ in range(4000)]
    share = {k: kinds.count(k) / len(kinds) for k in gd.STEP_KINDS}
    assert abs(share["press"] - 0.5) < 0.03 and abs(share["small"] - 0.3) < 0.03 and abs(share["large"] - 0.2) < 0.03
    # a world that cannot press gets large grasps where presses were drawn
    assert "press" not in {gd.step_kind(cfg, rng, False) for _ in range(200)}


def test_bad_mix_is_bad_input():
    with pytest.raises(InputError, match="press_share"):
        gd.CollectConfig(small_grasp_share=0.7, press_share=0.5).validate()
    with pytest.raises(InputError, match="small_d_fraction"):
        gd.CollectConfig(small_d_fraction=(0.9, 1.2)).validate()


def test_sampled_press_is_at_a_cluster_below_its_top(rng):
    ds = toy_dataset(n_episodes=1, grasps=1)
    clusters = ds.state_clusters[0]
    clay = clusters.reshape(-1, 3)
    cfg = gd.CollectConfig(step_press_fraction=(0.6, 0.9))
    for _ in range(50):
        p, sel = gd.sample_press(clusters, clay, cfg, rng)
        top = gd.clay_top(clay, p.x, p.y)
        assert PRESS_BOUNDS["z"][0] <= p.z <= max(0.9 * top, PRESS_BOUNDS["z"][0]) + 1e-9
        c = clusters.mean(1)
        assert sel == int(np.argmin(((c - [p.x, p.y, p.z]) ** 2).sum(1)))


def test_mixed_sample_holds_real_presses_and_small_grasps():
    """The committed mixed sample (collected in the ci world): each press is stored in the 5D layout
    with the closed width, sits below the clay's top and lowers the region it pressed; small grasps
    close to near the clay's width."""
    ds = gd.load_dataset(MIX)
    assert set(ds.kind) == {"large", "small", "press"}
    press = ds.of_primitive("press")
    assert len(press) and np.all(press.actions[:, 4] == gd.PRESS_D) and np.all(press.actions[:, 2] >= 0.003)
    before, after = press.selected_pairs()
    top = lambda c: np.quantile(c[:, 2], 0.9)  # noqa: E731
    lowered = [top(a) < top(b) for a, b in zip(after, before)]
    assert np.mean(lowered) >= 0.75
    grasps = ds.of_primitive("grasp")
    assert len(grasps) + len(press) == len(ds) and set(grasps.kind) == {"large", "small"}
    with pytest.raises(InputError, match="primitive"):
        ds.of_primitive("poke")


def test_datasets_from_before_the_mix_load_as_large_grasps():
    ds = gd.load_dataset(TESTS_DATA / "action_sample")
    assert set(ds.kind) == {"large"} and set(ds.primitive) == {"grasp"}
    assert len(ds.of_primitive("grasp")) == len(ds) and len(ds.of_primitive("press")) == 0


def test_a_folder_collected_before_a_setting_existed_resumes(tmp_path):
    shutil.copytree(TESTS_DATA / "action_sample", tmp_path / "d")
    manifest = tmp_path / "d" / "collect.json"
    blob = json.loads(manifest.read_text())
    for k in ("small_grasp_share", "press_share", "small_d_fraction", "step_press_fraction"):
        blob["config"].pop(k, None)
    manifest.write_text(json.dumps(blob))
    cfg = gd.CollectConfig(**{**gd.CollectConfig().__dict__,
                              **{k: tuple(v) if isinstance(v, list) else v for k, v in blob["config"].items()}})
    gd._check_manifest(tmp_path / "d", cfg)  # the defaults of the new settings: the same collection
    with pytest.raises(InputError, match="press_share"):
        gd._check_manifest(tmp_path / "d", gd.CollectConfig(**{**cfg.__dict__, "press_share": 0.2}))


def test_press_model_output_becomes_a_press_in_bounds():
    g = Grasp(0.01, -0.02, 0.0, 0.3, 0.005)
    press, clamped = press_from_normalized(g.normalized())
    assert clamped and press.z == PRESS_BOUNDS["z"][0] and abs(press.x - 0.01) < 1e-6 and abs(press.rz - 0.3) < 1e-6
    press, clamped = press_from_normalized(Grasp(0.01, -0.02, 0.02, 0.3, 0.005).normalized())
    assert not clamped and abs(press.z - 0.02) < 1e-6
    case = lambda fn: GoalCase("cube", 0, 0, None, None, 0, {"function": fn})  # noqa: E731
    assert uses_press(case("flatten")) and not uses_press(case("thin"))


def test_table1_trains_a_press_model_per_row(tmp_path):
    from pipeline.action_model.table1 import Table1Config, run_table1

    cfg = Table1Config(data=str(MIX), out=str(tmp_path / "r"), work=str(tmp_path / "w"), goal_experiment=False,
                       representations=("cluster",), primitives=("grasp", "press"))
    out = run_table1(cfg, debug=True, progress=False)
    rows = {(r["representation"], r["model"]): r for r in csv.DictReader(open(out / "table1.csv"))}
    for m in ("VINN", "NN-greedy", "DM frozen", "DM unfrozen", "DM end-to-end"):
        assert ("Cluster", m) in rows and ("Cluster", f"{m} (press)") in rows
    assert ("-", "Random") in rows and ("-", "Random (press)") in rows
    rec = [json.loads(line) for line in (tmp_path / "w" / "results.jsonl").read_text().splitlines()]
    for r in rec:  # a press is scored on (x, y, z, rz) only; a grasp on all five
        assert len(r["test_mse_dims"]) == (4 if r["model"].startswith("press_") else 5)
    ck = json.loads((tmp_path / "w" / "seed0" / "cluster" / "press-frozen" / "config.json").read_text())
    assert ck["config"]["primitive"] == "press"
    with pytest.raises(InputError, match="no press tuples"):
        run_table1(Table1Config(data=str(TESTS_DATA / "action_sample"), out=str(tmp_path / "r2"),
                                work=str(tmp_path / "w2"), goal_experiment=False, primitives=("grasp", "press")),
                   debug=True, progress=False)


def test_overlap_and_within():
    a = np.linspace(0, 1, 200)
    assert overlap(a, a) == pytest.approx(1.0)
    assert overlap(a, a + 5) == 0.0
    assert within(a, a, 0.0, 1.0) == 1.0 and within(a + 5, a) == 0.0
    assert overlap(a, np.array([])) is None and quantiles(np.array([]))["n"] == 0


def test_changes_report_of_the_mixed_sample(tmp_path):
    ds = gd.load_dataset(MIX)
    report, raw = compare(ds, ChangesConfig(synthetic_n=50))
    assert set(report["steps"]) == {"all", "large", "small", "press"}
    assert report["steps"]["all"]["n"] == len(ds) and report["requests"]["synthetic"]["n"] == 50
    for q in report["steps"].values():
        assert 0 < q["q05"] <= q["q50"] <= q["q95"] < 30  # millimetres
    assert all(0 <= v <= 1 for v in report["overlap"].values())
    assert "requested: synthetic" in raw and "step: press" in raw


def test_trial_requests_read_refinement_steps(tmp_path):
    t = tmp_path / "trial"
    (t / "steps" / "0003").mkdir(parents=True)
    (t / "steps" / "0004").mkdir(parents=True)
    (t / "trial.json").write_text("{}")
    (t / "steps" / "0003" / "action.json").write_text(json.dumps({"kind": "place"}))
    (t / "steps" / "0004" / "action.json").write_text(json.dumps({"kind": "press", "cd_to_subgoal_before": 0.0021}))
    assert trial_requests([t]).tolist() == pytest.approx([2.1])
    with pytest.raises(InputError, match="no trial.json"):
        trial_requests([tmp_path])


def test_cli_changes_writes_report_and_figure(tmp_path, capsys):
    assert main(["train", "changes", "--data", str(MIX), "--out", str(tmp_path), "--set", "synthetic_n=20"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert printed["requests"]["synthetic"]["n"] == 20
    assert (tmp_path / "changes.png").stat().st_size > 1000
    assert json.loads((tmp_path / "changes.json").read_text())["steps"]["press"]["n"] == printed["steps"]["press"]["n"]


@pytest.mark.slow
def test_table1_seeds_as_local_tasks_equal_inline(tmp_path):
    """--executor local trains each seed in its own process into the shared work folder; the report
    is the one an inline run writes (training is deterministic for a seed)."""
    from dataclasses import replace

    from pipeline.action_model.table1 import Table1Config, run_table1
    from pipeline.action_model.train import debug_config

    torch.set_num_threads(1)  # as each local task runs (float sums depend on the thread count)
    base = Table1Config(data=str(MIX), goal_experiment=False, representations=("cluster",), model="dm-tiny",
                        seeds=(0, 1), primitives=("grasp", "press"))
    base = replace(base, pretrain=debug_config(base.pretrain), actions=debug_config(base.actions))
    runs = {}
    for ex in ("inline", "local"):
        cfg = replace(base, out=str(tmp_path / ex / "r"), work=str(tmp_path / ex / "w"))
        out = run_table1(cfg, progress=False, executor=ex, workers=2)
        runs[ex] = list(csv.DictReader(open(out / "table1.csv")))
    assert runs["inline"] == runs["local"] and len(runs["local"]) == 12
    assert (tmp_path / "local" / "w" / "report-seed1" / "table1.csv").exists()


def test_table1_aggregates_goal_runs_by_the_primitive_that_acted(tmp_path):
    from pipeline.action_model.table1 import Table1Config, _Results, aggregate

    res = _Results(tmp_path)
    res.add_mse({"seed": 0, "representation": "cluster", "model": "frozen", "val_mse": 0.1, "test_mse": 0.1})
    runs = [("grasp", 2.0, 4.0), ("grasp", 2.0, 3.0), ("press", 2.0, 1.0), ("press", 2.0, 1.6), ("press", 2.0, 2.2)]
    for i, (prim, before, after) in enumerate(runs):
        res.add_goal({"seed": 0, "representation": "cluster", "model": "frozen", "run": i, "primitive": prim,
                      "region_cd_before": before, "region_cd_after": after, "moved": after < before,
                      "cd": 0.003, "emd": 0.003, "hd": 0.01})
    row = aggregate(res, Table1Config(representations=("cluster",), seeds=(0,)))[0]
    assert (row["_grasp_runs"], row["_press_runs"]) == (2, 3)
    assert row["_grasp_moved"] == 0.0 and row["_press_moved"] == pytest.approx(2 / 3)
    assert row["_press_cd_ratio"] == pytest.approx(0.8) and row["_grasp_cd_ratio"] == pytest.approx(1.75)
    assert row["_cd_ratio"] == pytest.approx(1.1) and row["moved_toward_goal"] == pytest.approx(0.4)
