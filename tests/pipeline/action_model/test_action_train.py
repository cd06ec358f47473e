"""Training runs end to end on tiny data: pre-training, the three DM modes, resume, the CLI, Table 1."""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch

from pipeline.action_model.checkpoint import read_checkpoint
from pipeline.action_model.grasp_data import load_dataset
from pipeline.action_model.policy import DirectPolicy, GraspPredictor
from pipeline.action_model.table1 import COLUMNS, Table1Config, run_table1
from pipeline.action_model.train import (ActionConfig, PretrainConfig, dataset_inputs, pretrain, read_metrics,
                                         train_actions)
from pipeline.cli.main import main
from pipeline.common.errors import InputError
from pipeline.world.base import Grasp
from repo_paths import TESTS_DATA

torch.set_num_threads(1)
SAMPLE = str(TESTS_DATA / "action_sample")


@pytest.fixture(scope="module")
def pretrained(tmp_path_factory):
    out = tmp_path_factory.mktemp("pre") / "run"
    return pretrain(PretrainConfig(data=SAMPLE, representation="cluster"), out, debug=True, progress=False)


def test_pretrain_writes_config_metrics_and_full_checkpoint(pretrained):
    run = pretrained.parent
    assert json.loads((run / "config.json").read_text())["config"]["model"] == "dm-tiny"
    lines = read_metrics(run)
    assert [m["epoch"] for m in lines] == [1, 2] and all(np.isfinite(m["train_loss"]) for m in lines)
    blob = read_checkpoint(pretrained)
    assert blob["kind"] == "pretrain" and blob["label"] == {"gamma": 0.5, "scale": 1000.0}
    assert blob["model_config"]["n_points"] == 32 and blob["config"]["data"] == SAMPLE
    assert (run / "pretrain_set.npz").exists() and (run / "inputs-cluster.npz").exists()


@pytest.mark.parametrize("mode", ["frozen", "unfrozen", "end_to_end"])
def test_action_modes_train_and_reload(pretrained, tmp_path, mode):
    cfg = ActionConfig(data=SAMPLE, mode=mode, pretrained=str(pretrained) if mode != "end_to_end" else "")
    best = train_actions(cfg, tmp_path / mode, debug=True, progress=False)
    blob = read_checkpoint(best)
    assert blob["kind"] == "actions" and blob["embedding_frozen"] == (mode == "frozen")
    pre = read_checkpoint(pretrained)["state_dict"]
    emb_same = all(torch.equal(blob["state_dict"][k], v) for k, v in pre.items() if k.startswith("embedding."))
    assert emb_same == (mode == "frozen")  # frozen keeps the pre-trained embedding exactly
    ds = load_dataset(SAMPLE).part("test")
    pol = DirectPolicy.from_checkpoint(best)
    s, g = dataset_inputs(ds, "cluster", pol.model.cfg.n_points)
    p1 = pol.predict(s, g)
    p2 = DirectPolicy.from_checkpoint(best).predict(s, g)
    assert p1.shape == (len(ds), 5) and np.array_equal(p1, p2)
    grasp = GraspPredictor.from_checkpoint(best).predict_grasp(ds.state_clusters[0], ds.next_clusters[0],
                                                               int(ds.selected[0]))
    assert isinstance(grasp, Grasp)
    grasp.validate()


def test_context_model_predicts_grasps_in_the_selected_clusters_frame(tmp_path):
    from pipeline.action_model.representation import REPRESENTATIONS, frame_anchors, to_frame
    from pipeline.cli.train_cmd import REPRESENTATION_CHOICES

    assert REPRESENTATION_CHOICES == REPRESENTATIONS
    cfg = ActionConfig(data=SAMPLE, representation="context", mode="end_to_end")
    best = train_actions(cfg, tmp_path / "ctx", debug=True, progress=False)
    blob = read_checkpoint(best)
    assert blob["representation"] == "context" and blob["model_config"]["centre"] is False
    ds = load_dataset(SAMPLE)
    pol = DirectPolicy.from_checkpoint(best)
    s, g = dataset_inputs(ds, "context", pol.model.cfg.n_points)
    framed = pol.predict(s, g)
    grasps = GraspPredictor.from_checkpoint(best).predict_grasps(ds.state_clusters, ds.next_clusters, ds.selected)
    world = np.array([gr.as_array() for gr in grasps])
    from pipeline.world.base import normalize_actions

    # the predictor turns the model's framed output back into world grasps about each selected cluster
    assert np.allclose(to_frame(normalize_actions(world), frame_anchors("context", ds)), framed, atol=1e-4)


def test_resume_continues_and_refuses_to_overwrite(pretrained, tmp_path):
    cfg = ActionConfig(data=SAMPLE, mode="frozen", pretrained=str(pretrained))
    train_actions(cfg, tmp_path / "r", debug=True, progress=False)
    with pytest.raises(InputError, match="--resume"):
        train_actions(cfg, tmp_path / "r", debug=True, progress=False)
    from pipeline.action_model.train import debug_config

    longer = replace(debug_config(cfg), epochs=3)
    train_actions(longer, tmp_path / "r", resume=True, progress=False)
    assert [m["epoch"] for m in read_metrics(tmp_path / "r")] == [1, 2, 3]
    # resuming under another config would mix two runs: refused, naming the field; nothing changes
    with pytest.raises(InputError, match="augment_mirror") as e:
        train_actions(replace(longer, epochs=4, augment_mirror=True), tmp_path / "r", resume=True, progress=False)
    assert e.value.field == "augment_mirror"
    assert [m["epoch"] for m in read_metrics(tmp_path / "r")] == [1, 2, 3]
    assert json.loads((tmp_path / "r" / "config.json").read_text())["config"]["augment_mirror"] is False


def test_mismatched_representation_is_bad_input(pretrained, tmp_path):
    with pytest.raises(InputError, match="pre-trained on 'cluster'"):
        train_actions(ActionConfig(data=SAMPLE, mode="frozen", representation="flow", pretrained=str(pretrained)),
                      tmp_path / "x", debug=True, progress=False)
    with pytest.raises(InputError, match="--pretrained"):
        train_actions(ActionConfig(data=SAMPLE, mode="unfrozen"), tmp_path / "y", debug=True, progress=False)


def test_cli_pretrain_actions_evaluate(tmp_path, capsys):
    assert main(["train", "pretrain", "--data", SAMPLE, "--out", str(tmp_path / "p"), "--debug", "--quiet",
                 "--representation", "flow"]) == 0
    ck = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["checkpoint"]
    assert main(["train", "actions", "--data", SAMPLE, "--out", str(tmp_path / "a"), "--debug", "--quiet",
                 "--representation", "flow", "--pretrained", ck, "--set", "lr=0.002"]) == 0
    best = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["checkpoint"]
    assert json.loads((tmp_path / "a" / "config.json").read_text())["config"]["lr"] == 0.002
    assert main(["train", "evaluate", "--checkpoint", best, "--data", SAMPLE]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["representation"] == "flow" and out["test_mse"] >= 0


def test_cli_bad_input_exits_2(tmp_path, capsys):
    assert main(["train", "actions", "--data", str(tmp_path), "--out", str(tmp_path / "a"), "--debug",
                 "--quiet", "--mode", "end_to_end"]) == 2
    assert "collect.json" in capsys.readouterr().err
    assert main(["train", "pretrain", "--data", SAMPLE, "--out", str(tmp_path / "b"), "--debug",
                 "--set", "epochs_typo=3"]) == 2
    assert "Valid:" in capsys.readouterr().err


def test_table1_debug_writes_every_row(tmp_path):
    cfg = Table1Config(data=SAMPLE, out=str(tmp_path / "report"), work=str(tmp_path / "work"), goal_experiment=False)
    out = run_table1(cfg, debug=True, progress=False, command=["sculpt", "train", "table1", "--debug"])
    rows = list(csv.DictReader(open(out / "table1.csv")))
    assert list(rows[0]) == COLUMNS
    got = {(r["representation"], r["model"]) for r in rows}
    for rep in ("Cluster", "Full", "Flow", "Context"):
        for m in ("VINN", "NN-greedy", "DM frozen", "DM unfrozen", "DM end-to-end"):
            assert (rep, m) in got
    assert ("-", "Random") in got and len(rows) == 21
    assert all(float(r["test_mse"]) >= 0 for r in rows)
    md = (out / "table1.md").read_text()
    assert "DEBUG RUN" in md and "sculpt train table1 --debug" in md
    # per-dimension test errors: the five dimensions average to the row's test MSE
    import json

    rec = [json.loads(line) for line in (tmp_path / "work" / "results.jsonl").read_text().splitlines()]
    for r in rec:
        assert len(r["test_mse_dims"]) == 5 and np.isclose(np.mean(r["test_mse_dims"]), r["test_mse"])
    assert "Test MSE per action dimension" in md
    # a second run reuses everything recorded (no retraining): the results file does not grow
    n = len((tmp_path / "work" / "results.jsonl").read_text().splitlines())
    ck = tmp_path / "work" / "seed0" / "context" / "frozen" / "best.pt"
    stamp = ck.stat().st_mtime_ns
    run_table1(cfg, debug=True, progress=False)
    assert len((tmp_path / "work" / "results.jsonl").read_text().splitlines()) == n
    assert ck.stat().st_mtime_ns == stamp  # complete representations are not even reloaded
    # recorded results belong to their dataset: another dataset in the same work folder is refused
    (tmp_path / "work" / "dataset.json").write_text(json.dumps({"fingerprint": "0000000000000000"}))
    with pytest.raises(InputError, match="another dataset"):
        run_table1(cfg, debug=True, progress=False)
    assert len((tmp_path / "work" / "results.jsonl").read_text().splitlines()) == n
    # ... and to their training config: rows trained otherwise are not passed off as this run's
    (tmp_path / "work" / "dataset.json").unlink()
    other = replace(cfg, actions=replace(cfg.actions, augment_rotate=True))
    with pytest.raises(InputError, match="actions.augment_rotate") as e:
        run_table1(other, debug=True, progress=False)
    assert e.value.field == "actions.augment_rotate" and "training.json" in str(e.value.file)
    assert len((tmp_path / "work" / "results.jsonl").read_text().splitlines()) == n


@pytest.mark.slow
@pytest.mark.parametrize("subgoal", ["modification", "grasp"])
def test_table1_debug_with_synthetic_goals_in_the_world(tmp_path, subgoal):
    from pipeline.action_model.evaluate import GoalConfig

    cfg = Table1Config(data=SAMPLE, out=str(tmp_path / "report"), work=str(tmp_path / "work"),
                       representations=("cluster",), goals=GoalConfig(subgoal=subgoal))
    out = run_table1(cfg, debug=True, progress=False)
    name = "goal_runs.jsonl" if subgoal == "modification" else "goal_runs-grasp.jsonl"
    assert [p.name for p in (tmp_path / "work").glob("goal_runs*.jsonl")] == [name]
    rows = list(csv.DictReader(open(out / "table1.csv")))
    for r in rows:
        assert float(r["cd"]) > 0 and float(r["hd"]) >= float(r["cd"]) / 2
        assert 0.0 <= float(r["moved_toward_goal"]) <= 1.0
    # the rules' reference row, on modification sub-goals only, with no MSE
    rules = [r for r in rows if r["model"].startswith("Rules")]
    assert len(rules) == (subgoal == "modification")
    assert all(r["test_mse"] == "nan" for r in rules)


@pytest.mark.slow
def test_dm_learns_toy_grasps_better_than_the_mean_and_random(tmp_path):
    from pipeline.action_model.baselines import RandomPolicy
    from pipeline.action_model.evaluate import mse
    from pipeline.action_model.toy import toy_dataset

    ds = toy_dataset(60, 3, p=64, seed=0)
    best = train_actions(ActionConfig(mode="end_to_end", model="dm-tiny", epochs=40, batch_size=16, lr=3e-3),
                         tmp_path / "e2e", data=ds, progress=False)
    te = ds.part("test")
    s, g = dataset_inputs(te, "cluster", 32)
    y = te.actions_normalized()
    dm = mse(DirectPolicy.from_checkpoint(best).predict(s, g), y)
    mean = mse(np.broadcast_to(ds.part("train").actions_normalized().mean(0), y.shape), y)
    assert dm < 0.8 * mean and dm < 0.2 * mse(RandomPolicy(0).predict(s), y)


def test_region_points_is_the_voronoi_cell_of_the_selected_centroid():
    from pipeline.action_model.evaluate import region_points

    centroids = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]])
    clay = np.array([[0.001, 0, 0], [0.009, 0, 0], [0.011, 0, 0], [0.03, 0, 0]])
    assert np.allclose(region_points(clay, centroids, 0)[:, 0], [0.001, 0.009])
    assert np.allclose(region_points(clay, centroids, 1)[:, 0], [0.011, 0.03])
    assert len(region_points(clay[:2], centroids, 1)) == 2  # the clay left the region: all of it


def test_grasp_subgoals_are_reached_by_the_hidden_grasp():
    """Sub-goals made by a hidden grasp: executing that grasp again moves the region to its sub-goal
    (the world is deterministic); a grasp beside the clay leaves it where it was."""
    from pipeline.action_model.evaluate import GoalConfig, make_goal_cases, run_policy_on_case
    from pipeline.world.base import normalize_actions

    cfg = GoalConfig(preset="ci", shapes=("cube", "ring"), inits=1, runs=2, subgoal="grasp")
    cases, world = make_goal_cases(cfg)
    assert all(c.modification["function"] == "grasp" for c in cases)

    class Fixed:
        def __init__(self, grasp):
            self.a = normalize_actions(np.array([[grasp[k] for k in ("x", "y", "z", "rz", "d")]]))

        def predict(self, state, goal):
            return self.a

    for case in cases:
        hidden = run_policy_on_case(Fixed(case.modification["grasp"]), "cluster", 32, case, world, cfg, seed=0)
        assert hidden["moved"] and hidden["region_cd_after"] < hidden["region_cd_before"]
        away = dict(case.modification["grasp"], x=0.06, y=0.06)  # the action box's corner: no clay there
        assert not run_policy_on_case(Fixed(away), "cluster", 32, case, world, cfg, seed=0)["moved"]
    with pytest.raises(InputError, match="sub-goal kind"):
        make_goal_cases(GoalConfig(subgoal="dream"))


def test_the_rules_reference_acts_on_modification_subgoals_only():
    """The Table 1 reference row: the pipeline's press rule on a flatten sub-goal, its grasp rule on the
    others, executed and measured as a policy's action; a sub-goal with no modification is refused."""
    from pipeline.action_model.evaluate import GoalConfig, make_goal_cases, run_rule_on_case
    from pipeline.action_model.table1 import RULE_KEY

    cfg = GoalConfig(preset="ci", shapes=("cube",), inits=1, runs=4)
    cases, world = make_goal_cases(cfg)
    for case in cases:
        out = run_rule_on_case(case, world, cfg, seed=0)
        assert out["primitive"] == ("press" if case.modification["function"] == "flatten" else "grasp")
        assert out["region_cd_before"] > 0 and np.isfinite(out["region_cd_after"])
    hidden = replace(cases[0], modification={"function": "grasp", "grasp": {}})
    with pytest.raises(ValueError, match="modification sub-goal"):
        run_rule_on_case(hidden, world, cfg, seed=0)
    # the row exists only where sub-goals are modifications and the experiment runs
    assert RULE_KEY in Table1Config().keys("-")
    assert RULE_KEY not in Table1Config(goals=GoalConfig(subgoal="grasp")).keys("-")
    assert RULE_KEY not in Table1Config(goal_experiment=False).keys("-")
    assert RULE_KEY not in Table1Config().keys("cluster")
