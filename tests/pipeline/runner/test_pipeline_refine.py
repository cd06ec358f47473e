"""The pipeline's fine stage at the ci preset: it sculpts after it places (presses for 'flatten', checked
grasps from the action model), writes goal.ply, tells the reasoner what it cannot make, resumes a
world that cannot be replayed from its recorded captures, and refuses bad input with one line."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.common.errors import InputError
from pipeline.runner import TrialConfig
from pipeline.runner.stages import Decision, coarse_stage, refine_stage
from pipeline.runner.trial import config_of_trial, run_trial
from pipeline.subgoal.grasp_check import check_grasp, narrowing_direction
from pipeline.trial import TrialReader
from pipeline.world.base import WORLDS, Grasp, Press

THIN = json.dumps({"done": False, "reason": "scripted: thin the bottom cluster across the line (along y)",
                   "modifications": [{"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": 0.5}]})


def _cfg(checkpoint: str, **kw) -> TrialConfig:
    """A line trial at `ci`; on the paper's sub-goal forms, one action per sub-goal, as these tests were written
    for (the volume-kept forms, regions and pursuits: test_subgoal_pursuit.py)."""
    base = dict(prompt="line", seed=0, preset="ci", source="pipeline", action_model=checkpoint,
                max_refine_steps=2, render_cameras=("iso",), subgoal_volume="paper", subgoal_actions=1)
    return TrialConfig(**{**base, **kw})


# --- the rule reasoner's pipeline refines 'line' with presses, and goal.ply is written ---------------
@pytest.fixture(scope="module")
def line_trial(tmp_path_factory, checkpoint) -> Path:
    """A line trial of two refinement actions on the paper's sub-goal forms, one action per sub-goal (the
    reach tools' and the bench's scenario; the volume-kept forms and pursuits: test_subgoal_pursuit.py)."""
    out = tmp_path_factory.mktemp("pipeline") / "line"
    meta = run_trial(_cfg(checkpoint), out)
    assert meta["status"] == "done", meta["reason"]
    return out


def test_pipeline_presses_after_it_places(line_trial):
    r = TrialReader(line_trial)
    steps = r.steps()
    kinds = [s.action["kind"] for s in steps]
    assert kinds[:4] == ["place"] * 4 and len(kinds) == 6
    for s in steps[4:]:  # the rule reasoner flattens the ball-high line: the press rule executes it
        assert s.action["kind"] == "press" and s.action["modification"]["function"] == "flatten"
        assert s.action["chosen_by"].startswith("press rule") and s.action["world"]["contact"]
        assert set(s.action["press"]) == {"x", "y", "z", "rz"} and s.action["press"]["z"] >= 0.003
    refine = [e for e in r.events() if e["kind"] == "refine"]
    assert [e["outcome"] for e in refine] == ["press", "press"]


def test_bench_pairs_each_judged_action_with_its_true_change(line_trial):
    """bench.bench_shapes.measure_trial replays the trial: each action the effect model judged gets its
    predicted change beside the true change of the particles' distance to goal.ply."""
    from bench.bench_shapes import judged_prediction, measure_trial

    m = measure_trial(line_trial)
    judged = [s.action for s in TrialReader(line_trial).steps() if judged_prediction(s.action) is not None]
    assert judged and len(m["effect_predicted_mm"]) == len(m["effect_true_mm"]) == len(judged)
    assert m["effect_predicted_mm"] == [judged_prediction(a) for a in judged]
    assert sum(m["effect_true_mm"]) == pytest.approx(m["final_mm"] - m["placed_mm"], abs=1e-9)


def test_reach_reads_each_refinement_actions_distances_as_the_pipeline_measured_them(line_trial):
    """pipeline.action_model.reach rebuilds each action's sub-goal from the step before's clusters.npz and
    finds the cluster after through the warm-started permutation: the distances it would compute from the
    files are the ones the pipeline logged live."""
    from pipeline.action_model.reach import trial_reach
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import Modification, apply_modification
    from pipeline.perception.perceive import Perceived
    from pipeline.runner.stages import cluster_now

    r = TrialReader(line_trial)
    steps = {s.index: s for s in r.steps()}
    recs = trial_reach(line_trial)
    assert [x["step"] for x in recs] == [4, 5] and {x["source"] for x in recs} == {"press rule"}
    for x in recs:
        mod = Modification.from_dict(steps[x["step"]].action["modification"])
        before = steps[x["step"] - 1].clusters()["clusters"]
        goal = apply_modification(before, mod)[mod.cluster]
        after = Perceived.from_npz_dict(steps[x["step"]].clusters())
        assert chamfer(before[mod.cluster], goal) * 1000 == pytest.approx(x["before_mm"], rel=1e-5)
        assert chamfer(after.clusters[cluster_now(after, mod.cluster)], goal) * 1000 == pytest.approx(x["after_mm"],
                                                                                                      rel=1e-5)
        # flatten asks the height scaled by 1 - weight / 2; a press lowers it
        assert x["extent_goal_mm"][0] == pytest.approx(x["extent_before_mm"][0] * (1 - mod.weight / 2), rel=1e-6)
        assert x["extent_after_mm"][0] < x["extent_before_mm"][0]


def test_search_replays_the_trial_and_tries_single_actions_at_each_step(line_trial, tmp_path, monkeypatch):
    """pipeline.action_model.reach_search: the replayed recorded action reproduces the logged distance, each
    step gets its candidates' best, and a rerun reuses what the folder holds (a changed config is refused)."""
    from pipeline.action_model import reach_search
    from pipeline.action_model.reach_search import SearchConfig, search_trials

    cfg = SearchConfig(turns=2, d_fractions=(0.6,), press_turns=1, press_depths=(0.0,), kinds=("press",))
    rep = search_trials([line_trial], tmp_path / "r", cfg, progress=False)
    recs = rep["records"]
    assert [r["step"] for r in recs] == [4, 5] and all(r["recorded_matches"] for r in recs)
    for r in recs:
        assert r["candidates_n"] >= 3 and r["best_press_after_mm"] is not None
        assert r["best_after_mm"] == min(r["best_grasp_after_mm"], r["best_press_after_mm"])
        assert r["before_recomputed_mm"] == pytest.approx(r["before_mm"], rel=1e-5)
        assert r["best_action"]["kind"] == ("press" if r["best_press_after_mm"] < r["best_grasp_after_mm"] else "grasp")
        weights = [w["weight"] for w in r["other_weights"]]
        assert weights == [w for w in cfg.weights if w != r["weight"]] and weights
        # a smaller flatten asks less: the clay is nearer to it before
        assert all(w["before_mm"] < r["before_mm"] for w in r["other_weights"] if w["weight"] < r["weight"])
    assert rep["summary"]["flatten"]["n"] == 2 and rep["summary"]["all"]["recorded_matches_pct"] == 100.0
    monkeypatch.setattr(reach_search, "_distance_after", lambda *a, **k: pytest.fail("re-ran a searched step"))
    assert search_trials([line_trial], tmp_path / "r", cfg, progress=False)["records"] == recs
    # a folder made before the sources' fields existed was made with their defaults: still resumed
    cfg_file = tmp_path / "r" / "search" / "config.json"
    old = {k: v for k, v in json.loads(cfg_file.read_text()).items() if k not in ("models", "rules", "random")}
    cfg_file.write_text(json.dumps(old))
    assert search_trials([line_trial], tmp_path / "r", cfg, progress=False)["records"] == recs
    with pytest.raises(InputError) as e:
        search_trials([line_trial], tmp_path / "r", SearchConfig(turns=3), progress=False)
    assert "config.json" in str(e.value)


def test_search_sources_meet_on_the_trials_own_subgoals(line_trial, tmp_path):
    """SearchConfig's sources with the grid off: the packaged press model, the press rule and Random act from
    each replayed state for its sub-goal, measured as the trial's own action was."""
    from pipeline.action_model.reach_search import SearchConfig, search_trials
    from pipeline.cli.run_cmd import DEFAULT_PRESS_MODEL

    cfg = SearchConfig(turns=0, press_turns=0, kinds=("press",), models=(str(DEFAULT_PRESS_MODEL),), rules=True,
                       random=2)
    rep = search_trials([line_trial], tmp_path / "s", cfg, progress=False)
    model = f"model {DEFAULT_PRESS_MODEL}"
    checked = 0
    for r in rep["records"]:
        assert r["candidates_n"] == 0 and r["best_after_mm"] is None and r["best_action"] is None
        assert [x["name"] for x in r["sources"]] == [model, "press rule", "random", "random"]
        assert all(x["action"]["kind"] == "press" for x in r["sources"])
        assert r["sources"][2]["action"] != r["sources"][3]["action"]  # two draws
        for x in r["sources"]:
            assert x["closer_pct"] == pytest.approx(100 * (1 - x["after_mm"] / r["before_mm"]))
        step = {s.index: s for s in TrialReader(line_trial).steps()}[r["step"]]
        if step.action["chosen_by"] == "press rule (pipeline.subgoal.press_rule)":  # the rule's own press was made
            rule = r["sources"][1]["action"]["press"]
            assert rule == pytest.approx(step.action["press"], abs=1e-6)  # the same state gives the rule the same press
            assert r["sources"][1]["after_mm"] == pytest.approx(r["recorded_after_mm"], abs=1e-3)
            checked += 1
    assert checked >= 1
    s = rep["summary"]["flatten"]
    assert s["best_closer_median_pct"] is None and s["any_moved_pct"] is None
    assert set(s["sources"]) == {"recorded", model, "press rule", "random"}
    assert s["sources"]["random"]["n"] == 2 * s["n"] and s["sources"]["recorded"]["n"] == s["n"]
    # every policy's action is the same from the same state: a second folder measures the same
    again = search_trials([line_trial], tmp_path / "s2", cfg, progress=False)
    assert [r["sources"] for r in again["records"]] == [r["sources"] for r in rep["records"]]


def test_pipeline_trial_writes_its_goal_and_evaluation_measures_against_it(line_trial, tmp_path):
    r = TrialReader(line_trial)
    assert r.meta["goal"] == "goal.ply" and r.meta["goal_made"]["prior"] == "line"
    goal = r.goal_cloud()
    assert goal.shape == (4096, 3) and goal[:, 2].max() < 0.015
    assert any(e["kind"] == "goal" for e in r.events())
    import shutil

    from pipeline.common.io import read_json

    copy = tmp_path / "scored"
    shutil.copytree(line_trial, copy)
    assert main(["score", str(copy), "--no-pointclip"]) == 0
    scores = read_json(copy / "scores.json")
    assert scores["geometry_reason"] is None and scores["geometry"]["goal"] == "goal.ply"
    assert 0 < scores["geometry"]["cd"] < 0.01


# --- the grasp check ------------------------------------------------------------------------------
def _ball_cluster(rng, centre=(0.0, 0.0), r=0.009) -> np.ndarray:
    v = rng.normal(size=(256, 3))
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * r
    return v + np.array([centre[0], centre[1], 0.008])


def test_grasp_check_accepts_a_squeeze_that_makes_the_change():
    from pipeline.geometry.modify import thin

    rng = np.random.default_rng(0)
    state = _ball_cluster(rng)
    goal = thin(state, [0.0, 1.0, 0.0], 0.5)  # narrower along x
    assert np.allclose(np.abs(narrowing_direction(state, goal)), [1.0, 0.0], atol=0.05)
    assert check_grasp(Grasp(0.0, 0.0, 0.0101, 0.1, 0.012), state, goal) is None  # closes along x
    assert "degrees from the direction" in check_grasp(Grasp(0.0, 0.0, 0.0101, math.pi / 2 - 0.1, 0.012), state, goal)
    assert "outside its reach" in check_grasp(Grasp(0.03, 0.0, 0.0101, 0.0, 0.012), state, goal)
    assert "wider than the cluster" in check_grasp(Grasp(0.0, 0.0, 0.0101, 0.0, 0.03), state, goal)
    # off-centre along the closing axis: one fingertip would push the ball aside, not squeeze it
    assert "one fingertip closes outside" in check_grasp(Grasp(0.007, 0.0, 0.0101, 0.0, 0.012), state, goal)
    assert "under 60% of the sub-goal" in check_grasp(Grasp(0.0, 0.0, 0.0101, 0.0, 0.005), state, goal)
    # with the clay around it: a neighbour touching along the closing axis would be squeezed too
    neighbour = _ball_cluster(rng, centre=(0.017, 0.0))
    clay = np.concatenate([state, neighbour])
    assert "would move the clay around it" in check_grasp(Grasp(0.0, 0.0, 0.008, 0.1, 0.012), state, goal, clay=clay)
    alone = np.concatenate([state, _ball_cluster(rng, centre=(0.0, 0.04))])  # a neighbour off the closing axis
    assert check_grasp(Grasp(0.0, 0.0, 0.008, 0.1, 0.012), state, goal, clay=alone) is None
    flat = state.copy()
    flat[:, 2] = 0.5 * flat[:, 2]  # flatten changes no horizontal spread: no direction to check
    assert narrowing_direction(state, flat) is None
    assert check_grasp(Grasp(0.0, 0.0, 0.0101, 1.2, 0.012), state, flat) is None


def _predictor(monkeypatch, grasp_of):
    from pipeline.action_model import policy

    class Fixed:
        def predict_grasp(self, clusters, subgoal, cluster):
            return grasp_of(np.asarray(clusters)[cluster])

    monkeypatch.setattr(policy.GraspPredictor, "from_checkpoint", classmethod(lambda cls, path: Fixed()))


def test_a_grasp_that_cannot_make_the_change_is_not_executed_and_the_reasoner_is_told(
        script_subgoals, tmp_path, monkeypatch, checkpoint):
    made = script_subgoals(THIN, retries=0)
    # the model's grasp closes along x, where the sub-goal narrows the cluster along y
    _predictor(monkeypatch, lambda c: Grasp(float(c[:, 0].mean()), float(c[:, 1].mean()), 0.0101, 0.01,
                                            0.8 * float(np.ptp(c[:, 0]))))
    meta = run_trial(_cfg(checkpoint, effect_model=False, max_refine_steps=1, grasps="model"), tmp_path / "t")
    assert meta["status"] == "done"
    r = TrialReader(tmp_path / "t")
    assert [s.action["kind"] for s in r.steps()] == ["place"] * 4  # nothing executed
    rejected = [e for e in r.events() if e["kind"] == "action_rejected"]
    assert len(rejected) == 3 and all("degrees from the direction" in e["reason"] for e in rejected)
    done = [e for e in r.events() if e["kind"] == "refine"][-1]
    assert done["outcome"] == "done" and "cannot make any of the 3" in done["reason"]
    payloads = [q.payload["unavailable"] for q in made[0].requests]
    assert payloads[0] == [] and len(payloads[1]) == 1 and payloads[1][0]["function"] == "thin"
    assert payloads[1][0]["direction"] == [1.0, 0.0, 0.0]
    assert "the robot cannot make them" in made[0].requests[1].prompt


def test_model_or_rule_executes_the_rules_grasp_where_the_models_is_rejected(
        script_subgoals, tmp_path, monkeypatch, checkpoint):
    script_subgoals(THIN, retries=0)
    _predictor(monkeypatch, lambda c: Grasp(float(c[:, 0].mean()), float(c[:, 1].mean()), 0.0101, 0.01,
                                            0.8 * float(np.ptp(c[:, 0]))))  # wrong axis: rejected
    assert TrialConfig.grasps == "model_or_rule"
    meta = run_trial(_cfg(checkpoint, effect_model=False, max_refine_steps=1), tmp_path / "t")
    assert meta["status"] == "done"
    last = TrialReader(tmp_path / "t").steps()[-1]
    assert last.action["kind"] == "grasp" and last.action["chosen_by"].startswith("grasp rule")
    (tried,) = last.action["rejected_grasps"]
    assert tried["chosen_by"] == "action model" and "degrees from the direction" in tried["reason"]
    assert abs(math.remainder(last.action["grasp"]["rz"] - math.pi / 2, math.pi)) < 0.2  # closes along y


def test_a_grasp_that_makes_the_change_is_executed(script_subgoals, tmp_path, monkeypatch, checkpoint):
    script_subgoals(THIN, retries=0)
    _predictor(monkeypatch, lambda c: Grasp(float(c[:, 0].mean()), float(c[:, 1].mean()), 0.0101, math.pi / 2 - 0.01,
                                            0.8 * float(np.ptp(c[:, 1]))))
    meta = run_trial(_cfg(checkpoint, effect_model=False, max_refine_steps=1), tmp_path / "t")
    assert meta["status"] == "done"
    last = TrialReader(tmp_path / "t").steps()[-1]
    assert last.action["kind"] == "grasp" and last.action["chosen_by"].startswith("action model")
    assert last.action["world"]["contact"]


def test_a_press_the_world_refuses_is_logged_and_the_loop_goes_on(tmp_path, checkpoint):
    from pipeline.runner.steps import Timings
    from pipeline.trial import TrialWriter

    cfg = _cfg(checkpoint, max_refine_steps=2)
    writer = TrialWriter.create(tmp_path / "t", prompt="line", seed=0, config={}, source="pipeline")
    writer.write_plan({"prompt": "line", "cells": [[2, 2, 0]], "iterations": [], "prior": None})
    rec = coarse_stage(cfg, writer, Timings(), [[2, 2, 0]])
    asked = []

    def decide(it, obs):
        asked.append(it)
        return Decision("act", Press(0.0, 0.0, 0.001 if it == 0 else 0.008, 0.0))  # 1 mm: below the floor

    refine_stage(cfg, writer, rec, decide)
    refine = [e for e in TrialReader(tmp_path / "t").events() if e["kind"] == "refine"]
    assert asked == [0, 1] and refine[0]["outcome"] == "refused" and "field 'z'" in refine[0]["reason"]
    assert refine[1]["outcome"] == "press"


# --- a world that cannot be replayed resumes from its recorded captures ----------------------------
class _Killed(BaseException):
    pass


@pytest.fixture
def robot_world():
    """A simulator behind a robot's capabilities: not replayable, and its clay persists between
    'connections' (a new world object finds the clay as it was left, as a robot cell does)."""
    from pipeline.world.sim import SimWorld

    cells = {}

    class PersistentRobot(SimWorld):
        replayable = False

        def __init__(self, config, seed):
            super().__init__(config, seed=seed)
            self.placed_here = 0
            if "state" in cells:
                self.restore(cells["state"])
                self.history = list(cells["history"])

        def _keep(self):
            cells["state"], cells["history"] = self.snapshot(), list(self.history)

        def place_ball(self, cell):
            super().place_ball(cell)
            self.placed_here += 1
            self._keep()

        def press(self, action):
            super().press(action)
            self._keep()

    @WORLDS.register("test-robot")
    def _make(preset="ci", seed=0, overrides=None, **_):
        from pipeline.world.config import load_preset

        world = PersistentRobot(load_preset(preset, dict(overrides or {})), seed)
        cells.setdefault("made", []).append(world)
        return world

    yield cells
    WORLDS._items.pop("test-robot")


def test_a_world_that_cannot_be_replayed_resumes_without_replay(tmp_path, checkpoint, robot_world):
    cfg = _cfg(checkpoint, world_backend="test-robot", max_refine_steps=2)

    def kill_after_first_press(i, info):
        if info["kind"] == "press":
            raise _Killed()

    with pytest.raises(_Killed):
        run_trial(cfg, tmp_path / "t", on_step=kill_after_first_press)
    assert config_of_trial(tmp_path / "t").world_backend == "test-robot"
    meta = run_trial(config_of_trial(tmp_path / "t"), tmp_path / "t", resume=True)
    assert meta["status"] == "done"
    second = robot_world["made"][-1]
    assert second.placed_here == 0  # nothing was re-executed on the robot
    r = TrialReader(tmp_path / "t")
    assert [s.action["kind"] for s in r.steps()] == ["place"] * 4 + ["press"] * 2
    ev = [e for e in r.events() if e["kind"] == "resumed_without_replay"]
    assert len(ev) == 1 and ev[0]["world"] == "test-robot" and ev[0]["completed_steps"] == 5


# --- bad input: one line naming the field, nothing written ------------------------------------------
def _cli(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err[-1] if err else ""


def test_unknown_world_backend_exits_2_naming_the_field(tmp_path, capsys):
    rc, err = _cli(["oracle", "--prompt", "X", "--out", str(tmp_path / "t"), "--world-backend", "franka-lab"], capsys)
    assert rc == 2 and "field 'world_backend'" in err and "franka-lab" in err and "sim" in err
    assert not (tmp_path / "t").exists()


def test_a_goal_file_that_does_not_parse_exits_2_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "goal.ply"
    bad.write_text("not a ply file\n")
    rc, err = _cli(["oracle", "--prompt", "X", "--out", str(tmp_path / "t"), "--goal", str(bad)], capsys)
    assert rc == 2 and str(bad) in err and "not a PLY file" in err
    far = tmp_path / "far.npy"
    np.save(far, np.full((100, 3), 0.2))
    rc, err = _cli(["oracle", "--prompt", "X", "--out", str(tmp_path / "t"), "--goal", str(far)], capsys)
    assert rc == 2 and str(far) in err and "outside the workspace" in err
    assert not (tmp_path / "t").exists()


def test_a_goal_file_becomes_the_oracles_goal_and_plan(tmp_path):
    from pipeline.world.balls import sample_ball

    rng = np.random.default_rng(0)
    goal = np.concatenate([sample_ball(rng, 300) + [x, 0.0, 0.0075] for x in (-0.0075, 0.0075)])
    np.save(tmp_path / "two.npy", goal)
    meta = run_trial(TrialConfig(prompt="two balls", source="oracle", goal_file=str(tmp_path / "two.npy"),
                                 max_refine_steps=0), tmp_path / "t")
    assert meta["status"] == "done"
    from pipeline.prior.base import voxelize

    r = TrialReader(tmp_path / "t")
    want = {tuple(int(v) for v in c) for c in np.argwhere(voxelize(goal))}
    assert {tuple(c) for c in r.plan()["cells"]} == want and len(want) >= 2  # the file's occupancy, placed
    assert [s.action["kind"] for s in r.steps()] == ["place"] * len(want)
    assert r.meta["goal_made"]["method"] == "user file" and np.allclose(r.goal_cloud(), goal, atol=1e-6)


def test_resume_keeps_the_goal_it_wrote(line_trial, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(line_trial, copy)
    before = (copy / "goal.ply").read_bytes()
    with pytest.raises(InputError, match="never rewritten"):
        from pipeline.trial import TrialWriter

        TrialWriter(copy).write_goal(np.zeros((10, 3)), {})
    assert (copy / "goal.ply").read_bytes() == before


# --- the geometric grasp rule (the baseline of a learned model) -------------------------------------
@pytest.mark.parametrize("mod, axis", [
    ({"function": "thin", "direction": [0, 1, 0], "weight": 0.5}, 0.0),  # narrower along x
    ({"function": "shorten", "direction": [1, 0, 0], "weight": 0.5}, 0.0),
    ({"function": "lengthen", "direction": [0, 1, 0], "weight": 0.5}, 0.0),  # longer along y: squeezed along x
    ({"function": "thin", "direction": [0.7071, 0.7071, 0], "weight": 1.0}, -math.pi / 4),
    ({"function": "lengthen", "direction": [0, 0, 1], "weight": 0.5}, math.pi / 2),  # taller: along the wide y
])
def test_grasp_rule_closes_where_the_modification_narrows_the_cluster(mod, axis):
    from pipeline.geometry.modify import Modification, apply_modification
    from pipeline.subgoal.grasp_rule import grasp_for
    from pipeline.subgoal.search import expected_effect

    rng = np.random.default_rng(0)
    state = _ball_cluster(rng, centre=(0.01, -0.005))
    state[:, 1] = -0.005 + 1.3 * (state[:, 1] + 0.005)  # wider along y than along x
    m = Modification.from_dict({"cluster": 0, **mod})
    goal = apply_modification(state[None], m)[0]
    g = grasp_for(m, state, goal, z_min=0.0101)
    # a direction the modification names is exact; the cluster's own wide axis is its sample's
    tol = 0.1 if mod["direction"] == [0, 0, 1] else 1e-6
    assert abs(math.remainder(g.rz - axis, math.pi)) < tol
    assert (g.x, g.y) == pytest.approx(tuple(state[:, :2].mean(0))) and g.z == pytest.approx(0.0101)
    assert 0.005 <= g.d < float(np.ptp(state[:, :2] @ np.array([math.cos(g.rz), math.sin(g.rz)])))
    assert check_grasp(g, state, expected_effect(state, m)) is None  # the rule's grasp passes the check


def test_with_the_effect_model_the_executed_action_is_the_one_it_predicts_best(script_subgoals, tmp_path):
    from pipeline.subgoal.effect_model import MIN_GAIN

    script_subgoals(THIN, retries=0)
    meta = run_trial(_cfg(None, grasps="rule", action_model=None, max_refine_steps=1), tmp_path / "t")
    assert meta["status"] == "done"
    r = TrialReader(tmp_path / "t")
    last = r.steps()[-1].action
    if last["kind"] == "grasp":  # executed: the best of the candidates the model tried, each recorded
        preds = last["effect_model"]
        assert len(preds) >= 1 and all({"before_mm", "after_mm", "gain_pct", "chosen_by"} <= set(p) for p in preds)
        best = min(preds, key=lambda p: p["after_mm"])
        assert last["chosen_by"] == best["chosen_by"] and best["gain_pct"] >= 100 * MIN_GAIN
    else:  # none predicted to help: each rejection says so, with the predictions
        rejected = [e for e in r.events() if e["kind"] == "action_rejected"]
        assert rejected and all("effect model predicts" in e["reason"] and e["effect_model"] for e in rejected)
    assert TrialConfig().effect_model is True


def test_pipeline_with_rule_grasps_needs_no_model(tmp_path, script_subgoals):
    script_subgoals(THIN, retries=0)
    cfg = _cfg(None, grasps="rule", action_model=None, effect_model=False, max_refine_steps=1)
    meta = run_trial(cfg, tmp_path / "t")
    assert meta["status"] == "done"
    last = TrialReader(tmp_path / "t").steps()[-1]
    assert last.action["kind"] == "grasp" and last.action["chosen_by"].startswith("grasp rule")
    with pytest.raises(InputError, match="field 'grasps'"):
        TrialConfig(prompt="X", grasps="guess").validate()


def test_a_modification_whose_action_did_not_help_is_not_asked_for_again_at_once(
        script_subgoals, tmp_path, monkeypatch):
    from pipeline.geometry import distances

    made = script_subgoals(THIN, retries=0)
    monkeypatch.setattr(distances, "chamfer", lambda a, b, *k, **kw: 0.004)  # no action brings anything closer
    meta = run_trial(_cfg(None, grasps="rule", action_model=None, effect_model=False, max_refine_steps=2), tmp_path / "t")
    assert meta["status"] == "done"
    r = TrialReader(tmp_path / "t")
    (ineffective,) = [e for e in r.events() if e["kind"] == "modification_ineffective"]
    assert ineffective["modification"]["function"] == "thin"
    first, second = made[0].requests[0], made[0].requests[1]
    assert first.payload["unavailable"] == []
    assert [m["function"] for m in second.payload["unavailable"]] == ["thin"]


def test_grasp_rule_narrows_clay_in_steps():
    from pipeline.geometry.modify import Modification, apply_modification
    from pipeline.subgoal.grasp_rule import EXTENT_QUANTILES, MIN_SQUEEZE, grasp_for

    state = _ball_cluster(np.random.default_rng(1))
    lo, hi = np.quantile(state[:, 0], EXTENT_QUANTILES)  # the rule's width: outliers left out
    width = float(hi - lo)
    for fn, direction in (("shorten", (1.0, 0.0, 0.0)), ("thin", (0.0, 1.0, 0.0))):
        m = Modification(0, fn, direction, 1.0)  # asks for half the width along x at once
        g = grasp_for(m, state, apply_modification(state[None], m)[0], z_min=0.0101)
        assert g.d == pytest.approx(MIN_SQUEEZE * width) and abs(math.remainder(g.rz, math.pi)) < 1e-6
    gentle = Modification(0, "shorten", (1.0, 0.0, 0.0), 0.25)  # 12.5% narrower: the sub-goal's own width
    g = grasp_for(gentle, state, apply_modification(state[None], gentle)[0], z_min=0.0101)
    assert g.d == pytest.approx(0.875 * width, rel=0.02)


def test_grasp_check_refuses_a_squeeze_whose_plates_push_clay_across_a_gap():
    from pipeline.geometry.modify import Modification, apply_modification
    from pipeline.subgoal.grasp_check import swept_extent
    from pipeline.subgoal.search import expected_effect

    rng = np.random.default_rng(2)
    a, b = _ball_cluster(rng, centre=(0.0, -0.011)), _ball_cluster(rng, centre=(0.0, 0.011))  # a 4 mm gap in y
    m = Modification(0, "shorten", (0.0, 1.0, 0.0), 0.25)
    g = Grasp(0.0, float(a[:, 1].mean()), 0.0101, math.pi / 2, 0.8 * float(np.ptp(a[:, 1])))
    assert check_grasp(g, a, expected_effect(a, m)) is None  # the ball alone
    lo, hi = swept_extent(np.concatenate([a, b]), g)
    assert hi - lo > float(np.ptp(a[:, 1])) + 0.015  # the plate closing from +40 mm pushes the other ball
    why = check_grasp(g, a, expected_effect(a, m), clay=np.concatenate([a, b]))
    assert why is not None and "sweep" in why
    far = _ball_cluster(rng, centre=(0.0, 0.045))  # beyond the plates' opening: not pushed
    assert check_grasp(g, a, expected_effect(a, m), clay=np.concatenate([a, far])) is None
    assert apply_modification(a[None], m).shape == (1, 256, 3)


# --- a learned press model in the refine stage --------------------------------------------------------
def test_press_model_makes_the_flatten_presses(tmp_path, checkpoint, press_checkpoint):
    meta = run_trial(_cfg(checkpoint, max_refine_steps=1, effect_model=False, press_source="model",
                          press_model=press_checkpoint), tmp_path / "t")
    assert meta["status"] == "done", meta["reason"]
    step = TrialReader(tmp_path / "t").steps()[-1]
    assert step.action["kind"] == "press" and step.action["chosen_by"] == "press model"
    assert step.action["press"]["z"] >= 0.003


def test_press_model_and_rule_are_both_candidates_of_the_effect_model(tmp_path, checkpoint, press_checkpoint):
    meta = run_trial(_cfg(checkpoint, max_refine_steps=1, press_source="model_and_rule",
                          press_model=press_checkpoint), tmp_path / "t")
    assert meta["status"] == "done", meta["reason"]
    r = TrialReader(tmp_path / "t")
    judged = [s.action for s in r.steps() if s.action.get("effect_model")]
    judged += [e for e in r.events() if e["kind"] == "action_rejected" and e.get("effect_model")]
    assert judged, "the effect model judged no flatten"
    by = {p["chosen_by"] for p in judged[0]["effect_model"]}
    assert "press model" in by and any(b.startswith("press rule") for b in by)


def test_press_model_bad_input(tmp_path, checkpoint, press_checkpoint):
    with pytest.raises(InputError, match="press_model"):
        _cfg(checkpoint, press_source="model").validate()
    with pytest.raises(InputError, match="does not exist"):
        _cfg(checkpoint, press_source="model", press_model=str(tmp_path / "gone.pt")).validate()
    with pytest.raises(InputError, match="press_source"):
        _cfg(checkpoint, press_source="poke").validate()
    from pipeline.action_model.policy import GraspPredictor, PressPredictor

    with pytest.raises(InputError, match="not presses"):
        PressPredictor.from_checkpoint(checkpoint)
    with pytest.raises(InputError, match="not grasps"):
        GraspPredictor.from_checkpoint(press_checkpoint)


# --- which of a sub-goal answer's modifications is acted on ---------------------------------------------
def test_subgoal_choice_best_acts_on_the_modification_predicted_closest(tmp_path, checkpoint):
    """'best': every modification of the answer the robot can make is predicted, and the one the effect model
    predicts brings the clay closest is made; the step records what it was chosen among."""
    meta = run_trial(_cfg(checkpoint, max_refine_steps=1, subgoal_choice="best"), tmp_path / "t")
    assert meta["status"] == "done", meta["reason"]
    step = TrialReader(tmp_path / "t").steps()[-1]
    among = step.action["chosen_among"]
    assert len(among) >= 2
    chosen = min(p["after_mm"] for p in step.action["effect_model"])
    assert chosen == min(m["predicted_after_mm"] for m in among)
    assert step.action["modification"] in [m["modification"] for m in among]


def test_subgoal_choice_and_effect_target_bad_input():
    with pytest.raises(InputError, match="subgoal_choice"):
        TrialConfig(prompt="line", subgoal_choice="all").validate()
    with pytest.raises(InputError, match="effect_target"):
        TrialConfig(prompt="line", effect_target="volume").validate()
    with pytest.raises(InputError, match="effect_min_gain"):
        TrialConfig(prompt="line", effect_min_gain=1.5).validate()
    TrialConfig(prompt="line", effect_target="solid", effect_min_gain=0.01, grasps="rule").validate()


def test_effect_min_gain_refuses_what_the_model_predicts_too_little_of(tmp_path, checkpoint):
    """effect_min_gain: an action must be predicted closer by that share; at 99% nothing is made, and each
    refused modification is logged with the model's predictions (here on the 'solid' target)."""
    meta = run_trial(_cfg(checkpoint, effect_target="solid", effect_min_gain=0.99), tmp_path / "t")
    assert meta["status"] == "done", meta["reason"]
    r = TrialReader(tmp_path / "t")
    assert all(s.action["kind"] == "place" for s in r.steps())
    refused = [e for e in r.events() if e["kind"] == "action_rejected"]
    assert refused and all("predicts no candidate" in e["reason"] and e["effect_model"] for e in refused)
