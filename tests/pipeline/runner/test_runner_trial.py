"""The trial runner at the ci preset: the trial directory, resume after a kill, failures, bad input.

Small shapes ('line', 4 cells) and one or two refinement iterations keep it fast. The pipeline's
refinement needs a sub-goal that asks for a change and, for grasps, a grasp model: the model is a tiny
checkpoint trained here on the committed sample (tests/data/action_sample, debug scale, random
quality), and the reasoner is the rule-based one with its sub-goal role scripted (a fixed 'flatten'
modification, which the simulator's press executes), so that every test knows what is asked.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.common.io import read_json, read_jsonl
from pipeline.runner import TrialConfig
from pipeline.runner.trial import config_of_trial, run_trial
from pipeline.trial import TrialReader
import trial_digest as trial_digest_helpers

FLATTEN = json.dumps({"done": False, "reason": "scripted: flatten the bottom cluster",
                      "modifications": [{"cluster": 0, "function": "flatten", "direction": [0, 0, 1],
                                         "weight": 0.5}]})


def _pipeline_cfg(checkpoint: str, **kw) -> TrialConfig:
    base = TrialConfig(prompt="line", seed=0, preset="ci", source="pipeline", action_model=checkpoint,
                       max_refine_steps=2, render_cameras=("iso",))
    return replace(base, **kw)


# --- an oracle trial writes the whole trial directory --------------------------------------------
@pytest.fixture(scope="module")
def oracle_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("oracle") / "line"
    run_trial(TrialConfig(prompt="line", seed=0, preset="ci", source="oracle", max_refine_steps=1), out)
    return out


def test_oracle_trial_directory_is_complete(oracle_trial):
    r = TrialReader(oracle_trial)
    assert r.status == "done" and r.meta["reason"] is None and r.source == "oracle"
    assert config_of_trial(oracle_trial) == TrialConfig(prompt="line", seed=0, preset="ci", source="oracle",
                                                        max_refine_steps=1)
    assert {"placement", "perception", "rendering", "oracle_search"} <= set(r.meta["timings"])
    plan = r.plan()
    cells = [tuple(c) for c in plan["cells"]]
    assert plan["prompt"] == "line" and len(cells) == 4 and len(set(cells)) == 4
    for n, (i, j, k) in enumerate(cells):  # gravity: every ball rests on the table or an earlier ball
        assert all(0 <= v <= 4 for v in (i, j, k))
        assert k == 0 or (i, j, k - 1) in cells[:n]
    steps = r.steps()
    assert [s.index for s in steps] == list(range(len(steps))) and len(steps) >= len(cells)
    for s, cell in zip(steps, cells):
        assert s.action["kind"] == "place" and tuple(s.action["cell"]) == cell
        for name in ("cloud.ply", "clusters.npz", "action.json"):
            assert (s.path / name).is_file()
        assert set(s.images) == {("top", 224), ("iso", 224)}
        pts, cols = s.cloud()
        assert pts.shape[1] == 3 and cols is not None and len(pts) == len(cols) > 100
        cl = s.clusters()
        assert cl["clusters"].shape == (10, 256, 3)
    first, last = steps[0].clusters()["clusters"], steps[len(cells) - 1].clusters()["clusters"]
    spread = lambda c: np.ptp(c.reshape(-1, 3)[:, :2], axis=0).max()  # noqa: E731
    assert spread(last) > spread(first) + 0.02  # the line grows ball by ball (4 cells of 1.5 cm)
    assert set(r.final_images()) == {(c, px) for c in ("top", "iso") for px in (224, 512)}
    from PIL import Image

    assert Image.open(r.final_images()[("iso", 512)]).size == (512, 512)
    final, _ = r.final_cloud()
    assert np.array_equal(final, steps[-1].cloud()[0])  # final/ is the last capture
    kinds = [e["kind"] for e in r.events()]
    assert kinds[0] == "trial_started" and "plan" in kinds and kinds.count("step") == len(steps)
    assert "final" in kinds and kinds[-1] == "status" and r.events()[-1]["status"] == "done"
    assert any(e["kind"] == "refine" for e in r.events())


# --- resume after a kill equals the uninterrupted trial ------------------------------------------
Killed = trial_digest_helpers.Killed
_untimed = trial_digest_helpers.untimed
_digest = trial_digest_helpers.trial_digest


@pytest.mark.parametrize("effect_model", [False, True])
def test_resume_after_kill_mid_refinement_equals_uninterrupted(script_subgoals, tmp_path, checkpoint, effect_model):
    script_subgoals(FLATTEN)
    cfg = _pipeline_cfg(checkpoint, effect_model=effect_model)
    whole = run_trial(cfg, tmp_path / "whole")
    assert whole["status"] == "done"
    presses = [s for s in TrialReader(tmp_path / "whole").steps() if s.action["kind"] == "press"]
    # 4 placements, then the refinement presses (the effect model makes the second only if it predicts a gain)
    assert len(presses) == (1 if effect_model else 2) and presses[0].index == 4
    assert presses[0].action["chosen_by"].startswith("press rule") and presses[0].action["world"]["contact"]

    def kill_after_first_press(i, info):
        if info["kind"] == "press":
            raise Killed()

    with pytest.raises(Killed):
        run_trial(cfg, tmp_path / "cut", on_step=kill_after_first_press)
    assert TrialReader(tmp_path / "cut").status == "running"
    assert [s.index for s in TrialReader(tmp_path / "cut").steps()] == [0, 1, 2, 3, 4]
    # a step folder the kill cut short is dropped on resume
    (tmp_path / "cut" / "steps" / ".0005.partial").mkdir()
    (tmp_path / "cut" / "steps" / "0005").mkdir()
    (tmp_path / "cut" / "steps" / "0005" / "cloud.ply").write_text("half")
    before = (tmp_path / "cut" / "steps" / "0004" / "cloud.ply").read_bytes()
    resumed = run_trial(config_of_trial(tmp_path / "cut"), tmp_path / "cut", resume=True)
    assert resumed["status"] == "done"
    assert (tmp_path / "cut" / "steps" / "0004" / "cloud.ply").read_bytes() == before  # never rewritten
    a, b = _digest(tmp_path / "whole"), _digest(tmp_path / "cut")
    assert sorted(a) == sorted(b)
    assert [k for k in a if a[k] != b[k]] == []  # bit for bit: clouds, clusters, images, actions
    assert sum(k.endswith("cloud.ply") for k in a) == 4 + len(presses) + 1  # the steps and final/
    ev = read_jsonl(tmp_path / "cut" / "events.jsonl")
    assert [e["kind"] for e in ev].count("trial_resumed") == 1
    assert [e["iteration"] for e in ev if e["kind"] == "refine"] == [0, 1]


# --- failures are recorded and keep what was written ---------------------------------------------
def test_llm_failing_every_retry_fails_the_trial_with_steps_intact(script_subgoals, tmp_path, checkpoint):
    script_subgoals(None, retries=1)
    meta = run_trial(_pipeline_cfg(checkpoint, max_failed_subgoals=2), tmp_path / "t")
    assert meta["status"] == "failed"
    assert "sub-goal step failed 2 times" in meta["reason"] and "scripted outage" in meta["reason"]
    r = TrialReader(tmp_path / "t")
    assert [s.index for s in r.steps()] == [0, 1, 2, 3] and not r.has_final()
    for s in r.steps():
        pts, _ = s.cloud()
        assert len(pts) > 0 and s.clusters() is not None
    ev = r.events()
    refine = [e for e in ev if e["kind"] == "refine"]
    assert [e["outcome"] for e in refine] == ["failed", "failed"]
    # every attempt is in the log: 1 + 1 retry per request; an outage is not an answer, so it is never
    # cached (a resumed trial asks again) and the second request is sent again
    replies = [e for e in ev if e["kind"] == "llm" and e.get("type") == "llm_reply" and e.get("role") == "subgoal"]
    assert len(replies) == 4 and all(not e["valid"] and "scripted outage" in e["error"] for e in replies)
    results = [e for e in ev if e["kind"] == "llm" and e.get("type") == "llm_result" and e.get("role") == "subgoal"]
    assert [(e["ok"], e["cached"], e.get("unreachable")) for e in results] == [(False, False, True)] * 2
    assert ev[-1]["kind"] == "status" and ev[-1]["status"] == "failed"


class _DyingLLM:
    """An LLM (is_llm) that plans by the rules and stops answering at the sub-goal role."""

    @staticmethod
    def make(cfg, writer):
        from pipeline.llm.base import BackendError
        from pipeline.reasoner.rule import RuleReasoner

        class Dying(RuleReasoner):
            is_llm = True
            name = "dying"

            def _complete(self, messages, request):
                if request.role == "subgoal":
                    raise BackendError("connection refused (scripted: the server went away)")
                return super()._complete(messages, request)

        return Dying(prior=cfg.prior, seed=cfg.seed, max_retries=1, cache_dir=str(writer.root / "llm_cache"))


def test_an_llm_that_stops_answering_fails_the_trial_with_its_reason(tmp_path, checkpoint, monkeypatch):
    from pipeline.runner import pipeline_sculptor

    monkeypatch.setattr(pipeline_sculptor, "make_backend_for", _DyingLLM.make)
    meta = run_trial(_pipeline_cfg(checkpoint), tmp_path / "t")
    assert meta["status"] == "failed"
    assert "'dying' stopped answering (subgoal request)" in meta["reason"] and "--fallback rule" in meta["reason"]
    assert "connection refused" in meta["reason"]
    r = TrialReader(tmp_path / "t")
    assert [s.index for s in r.steps()] == [0, 1, 2, 3]  # the placements stay
    assert not any(e["kind"] == "refine" for e in r.events())  # no iteration was counted as a failed reply


def test_with_fallback_rule_the_rule_reasoner_answers_and_it_is_recorded(tmp_path, checkpoint, monkeypatch):
    from pipeline.runner import pipeline_sculptor

    monkeypatch.setattr(pipeline_sculptor, "make_backend_for", _DyingLLM.make)
    meta = run_trial(_pipeline_cfg(checkpoint, llm_fallback="rule"), tmp_path / "t")
    assert meta["status"] == "done" and meta["config"]["llm_fallback"] == "rule"
    ev = TrialReader(tmp_path / "t").events()
    fallbacks = [e for e in ev if e["kind"] == "llm" and e.get("type") == "llm_fallback"]
    assert fallbacks and all(e["role"] == "subgoal" and e["fallback"] == "rule" for e in fallbacks)
    assert "connection refused" in fallbacks[0]["reason"]


def test_replay_backend_without_recordings_fails_at_the_first_subgoal(tmp_path, checkpoint):
    """The 'replay' backend with an empty cache fails every request: the planner falls back to the
    prior (Algorithm 1), the sub-goal role has no fallback, so the trial fails after the placements."""
    cache = tmp_path / "empty_cache"
    cache.mkdir()
    cfg = _pipeline_cfg(checkpoint, llm="replay", llm_options={"cache_dir": str(cache)})
    meta = run_trial(cfg, tmp_path / "t")
    assert meta["status"] == "failed" and "replay cache miss" in meta["reason"]
    plan = read_json(tmp_path / "t" / "plan.json")
    assert plan["iterations"][0]["no_answer"].startswith("no valid answer")
    assert [s.index for s in TrialReader(tmp_path / "t").steps()] == [0, 1, 2, 3]
    assert list(cache.iterdir()) == []  # replay never writes the cache it reads


def test_diverged_simulation_fails_the_trial_with_steps_intact(script_subgoals, tmp_path, monkeypatch,
                                                               checkpoint):
    from pipeline.world.mpm import SimulationDiverged
    from pipeline.world.sim import SimWorld

    def diverge(self, action):
        raise SimulationDiverged("particle velocities exceeded the bound (scripted)")

    monkeypatch.setattr(SimWorld, "press", diverge)
    script_subgoals(FLATTEN)
    # the world diverges (the effect model's copy would too, and reject the press without failing the trial)
    meta = run_trial(_pipeline_cfg(checkpoint, effect_model=False), tmp_path / "t")
    assert meta["status"] == "failed" and meta["reason"].startswith("SimulationDiverged: particle velocities")
    r = TrialReader(tmp_path / "t")
    assert [s.index for s in r.steps()] == [0, 1, 2, 3]
    assert not (tmp_path / "t" / "steps" / "0004").exists()
    assert any(e["kind"] == "error" and "SimulationDiverged" in e["reason"] for e in r.events())


def test_a_press_the_effect_model_cannot_simulate_is_rejected_and_the_trial_goes_on(script_subgoals, tmp_path,
                                                                                   monkeypatch, checkpoint):
    from pipeline.world.mpm import SimulationDiverged
    from pipeline.world.sim import SimWorld

    def diverge(self, action):
        raise SimulationDiverged("particle velocities exceeded the bound (scripted)")

    monkeypatch.setattr(SimWorld, "press", diverge)  # the model's copy diverges on every press
    script_subgoals(FLATTEN)
    meta = run_trial(_pipeline_cfg(checkpoint), tmp_path / "t")
    assert meta["status"] == "done"
    r = TrialReader(tmp_path / "t")
    assert [s.action["kind"] for s in r.steps()] == ["place"] * 4  # nothing the model could not simulate was made
    rejected = [e for e in r.events() if e["kind"] == "action_rejected"]
    assert rejected and all("effect model could not simulate it" in e["reason"] for e in rejected)


# --- bad input exits 2 with one line, and nothing is lost ----------------------------------------
def _cli(argv, capsys) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return rc, err[-1] if err else ""


def test_bad_input_exits_2(tmp_path, capsys, monkeypatch, oracle_trial):
    monkeypatch.delenv("CLAYSCULPT_ACTION_MODEL", raising=False)
    rc, err = _cli(["run", "--prompt", "  ", "--out", str(tmp_path / "a"), "--max-refine-steps", "0"], capsys)
    assert rc == 2 and "prompt" in err and not (tmp_path / "a").exists()
    rc, err = _cli(["oracle", "--prompt", "line", "--preset", "nope", "--out", str(tmp_path / "b")], capsys)
    assert rc == 2 and "nope" in err and not (tmp_path / "b" / "trial.json").exists()
    (tmp_path / "notatrial").mkdir()
    rc, err = _cli(["run", "--resume", str(tmp_path / "notatrial")], capsys)
    assert rc == 2 and "notatrial" in err
    monkeypatch.setenv("CLAYSCULPT_ACTION_MODEL", str(tmp_path / "gone.pt"))  # the default, when set
    rc, err = _cli(["run", "--prompt", "line", "--out", str(tmp_path / "c")], capsys)
    assert rc == 2 and "gone.pt" in err and "does not exist" in err and not (tmp_path / "c").exists()
    before = _digest(oracle_trial), (oracle_trial / "trial.json").read_text()
    rc, err = _cli(["oracle", "--prompt", "line", "--out", str(oracle_trial)], capsys)
    assert rc == 2 and "already holds a trial" in err
    rc, err = _cli(["run", "--prompt", "line", "--max-refine-steps", "0", "--out", str(oracle_trial)], capsys)
    assert rc == 2 and "already holds a trial" in err
    assert (_digest(oracle_trial), (oracle_trial / "trial.json").read_text()) == before


def test_the_packaged_grasp_model_is_the_default(monkeypatch):
    from pipeline.cli.run_cmd import default_action_model

    monkeypatch.delenv("CLAYSCULPT_ACTION_MODEL", raising=False)
    path = default_action_model()
    assert path is not None and Path(path).is_file() and path.endswith("cluster-dm-frozen-ci.pt")


def test_resuming_a_finished_trial_changes_nothing(oracle_trial, capsys):
    files = {p: p.read_bytes() for p in oracle_trial.rglob("*") if p.is_file()}
    assert main(["oracle", "--resume", str(oracle_trial)]) == 0
    assert {p: p.read_bytes() for p in oracle_trial.rglob("*") if p.is_file()} == files


def test_bench_shapes_measures_the_oracle_line_on_its_particles(oracle_trial):
    """The replayed trial is the recorded one; the oracle's one refinement action lowers the distance to
    goal.ply; the four touching balls of a line are one piece."""
    from bench.bench_shapes import measure_trial

    m = measure_trial(oracle_trial)
    assert m["actions_n"] == 1 and m["pieces_n"] == 1
    assert 1.0 < m["final_mm"] < m["placed_mm"] < 9.0
    assert m["gain_pct"] == pytest.approx(100 * (1 - m["final_mm"] / m["placed_mm"]))
    assert m["effect_predicted_mm"] == m["effect_true_mm"] == []  # the oracle's search is not the effect model


@pytest.mark.slow
def test_sigkill_mid_trial_then_resume_equals_uninterrupted(tmp_path):
    """A real kill: `sculpt oracle` in a subprocess, SIGKILLed once its third step folder is complete."""
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = [sys.executable, "-m", "pipeline.cli.main", "oracle", "--prompt", "X", "--preset", "ci",
            "--max-refine-steps", "1"]
    subprocess.run(argv + ["--out", str(tmp_path / "whole")], check=True, capture_output=True)
    proc = subprocess.Popen(argv + ["--out", str(tmp_path / "cut")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    mark = tmp_path / "cut" / "steps" / "0002" / ".complete"
    t0 = time.time()
    while not mark.exists() and proc.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    r = TrialReader(tmp_path / "cut")
    assert r.status == "running" and not r.has_final() and 3 <= len(r.steps()) < 9
    assert main(["oracle", "--resume", str(tmp_path / "cut")]) == 0
    a, b = _digest(tmp_path / "whole"), _digest(tmp_path / "cut")
    assert sorted(a) == sorted(b)
    differ = [k for k in a if a[k] != b[k]]
    assert not [k for k in differ if not k.endswith(".png")]  # clouds, clusters, actions, plan: bit for bit
    for k in differ:  # OpenGL renders of the same clay in two processes may differ by a pixel's last bit
        _assert_nearly_same_image(tmp_path / "whole" / k, tmp_path / "cut" / k)


def _assert_nearly_same_image(a: Path, b: Path) -> None:
    """Same size, no pixel more than 2 levels apart, at most 0.05% of pixels different at all. (Seen:
    one pixel of a 224 px view one level apart between two processes rendering the same particles,
    with llvmpipe and Taichi on one thread and a fixed hash seed, in about half of the runs.)"""
    from PIL import Image

    x, y = (np.asarray(Image.open(p)).astype(int) for p in (a, b))
    assert x.shape == y.shape, a.name
    d = np.abs(x - y).max(axis=-1)
    assert d.max() <= 2 and (d > 0).mean() <= 5e-4, (a.name, int(d.max()), int((d > 0).sum()))


def test_oracle_run_width_measures_the_part_between_the_fingertips():
    from pipeline.runner.oracle import point_spacing, run_width

    g = (np.arange(8) + 0.5) * 0.00375  # a 3 cm x 3 cm lattice slab, two bars 1.5 cm apart along x
    X, Y, Z = np.meshgrid(g, g, g[:4], indexing="ij")
    slab = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    bars = np.concatenate([slab[slab[:, 0] < 0.0076], slab[slab[:, 0] > 0.0224]])
    sp = point_spacing(slab)
    assert abs(sp - 0.00375) < 1e-9
    assert abs(run_width(slab, np.array([0.015, 0.015, 0.007]), 0.0, sp) - 0.03) < 1e-6
    # across x from inside the first bar: only that bar's 7.5 mm, not the far one
    assert abs(run_width(bars, np.array([0.004, 0.015, 0.007]), 0.0, sp) - 0.0075) < 1e-6
    assert run_width(bars, np.array([0.015, 0.015, 0.007]), 0.0, sp) == 0.0  # in the gap: nothing to grasp


def test_oracle_candidates_thin_the_clay_to_the_goal():
    """Where the goal is narrower than the clay, the best candidates close across that direction, to
    the goal's width; no candidate closes wider than the clay is."""
    from pipeline.common.seeding import make_rng
    from pipeline.runner.oracle import candidate_grasps, point_spacing, run_width

    rng = np.random.default_rng(0)
    clay = rng.uniform([-0.02, -0.008, 0.0], [0.02, 0.008, 0.015], size=(3000, 3))  # 16 mm thick in y
    g = np.arange(-0.03, 0.0301, 0.0025)  # longer than the clay: every centre is inside it
    X, Y, Z = np.meshgrid(g, np.arange(-0.005, 0.00501, 0.0025), np.arange(0.0, 0.0151, 0.0025), indexing="ij")
    goal = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)  # 10 mm (+ one step) thick in y
    cands = candidate_grasps(clay, goal, 200, {"z_min": 0.01, "d_max": 0.06}, make_rng(0, "t"),
                             cells=[[2, 2, 0], [1, 2, 0], [3, 2, 0]])
    firsts = {}
    for c in cands:  # the best-ranked candidate at each cell centre
        firsts.setdefault((round(c.x, 4), round(c.y, 4)), c)
    for xy in ((0.0, 0.0), (-0.015, 0.0), (0.015, 0.0)):
        c = firsts[xy]
        assert abs(abs(c.rz) - np.pi / 2) < 1e-6  # across y, the direction the goal is thinner in
        assert abs(c.d - 0.0125) < 1e-6  # the goal's width there
    sp = point_spacing(clay)
    for c in cands:  # no squeeze closes wider than the slab of clay its plates sweep
        assert c.d < run_width(clay, np.array([c.x, c.y, c.z]), c.rz, sp, slab=(0.01, 0.01))


def test_an_oracle_trial_does_not_load_torch(tmp_path):
    """The oracle needs no learned model: its trial (world limits, clamping, search) runs without torch,
    which keeps each batch worker's start short."""
    import subprocess
    import sys

    code = ("import sys; from pipeline.runner import TrialConfig; from pipeline.runner.trial import run_trial; "
            f"m = run_trial(TrialConfig(prompt='line', source='oracle', preset='ci', max_refine_steps=1), {str(tmp_path / 't')!r}); "
            "assert m['status'] == 'done', m; assert 'torch' not in sys.modules, 'torch was imported'")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]


def _x_world_and_goal(preset: str = "ci"):
    from pipeline.prior import shape_prior
    from pipeline.prior.goal import goal_for
    from pipeline.world.sim import SimWorld

    cells = shape_prior("X", seed=0).cells()
    goal = np.asarray(goal_for("X", cells).cloud, np.float64)
    world = SimWorld(preset, seed=0)
    for c in cells:
        world.place_ball(c)
    return world, cells, goal


def test_the_join_pass_squeezes_each_ball_of_a_bar_across_it_then_presses_along_it():
    """An X's join pass: a squeeze at each of its eight arm balls with the closing axis across that ball's
    diagonal (none at the crossing, where the goal is no bar), then a press at every column with the pads
    along the bar (closing axis across it), one plan per depth, the deeper one PASS_DEEPER lower."""
    from pipeline.runner.oracle import PASS_DEEPER, PASS_SQUEEZE, goal_tops, join_passes
    from pipeline.world.base import CELL_SIZE, Grasp, Press, cell_center
    from pipeline.world.limits import world_limits

    world, cells, goal = _x_world_and_goal()
    plans = join_passes(world.particles(), goal, goal_tops(goal), cells, world.config, world_limits(world))
    assert len(plans) == len(PASS_DEEPER)
    for plan in plans:
        squeezes = [a for a in plan if isinstance(a, Grasp)]
        presses = [a for a in plan if isinstance(a, Press)]
        assert plan == squeezes + presses and len(squeezes) == 8 and len(presses) == 9
        def cell_and_bar(a):  # the action's cell (i, j) and the unit diagonal of the X's bar through it
            i, j = (int(round(v / CELL_SIZE)) + 2 for v in (a.x, a.y))
            return (i, j), (np.array([1.0, 1.0]) if (i - 2) == (j - 2) else np.array([1.0, -1.0])) / np.sqrt(2)

        for g in squeezes:
            (i, j), bar = cell_and_bar(g)
            assert (i, j) != (2, 2)
            assert abs(np.dot([np.cos(g.rz), np.sin(g.rz)], bar)) < 0.2  # closing across the bar
            assert abs(g.d - PASS_SQUEEZE * CELL_SIZE) < 1e-9
            assert np.allclose((g.x, g.y), cell_center((i, j, 0))[:2])
        for p in presses:
            if (round(p.x, 4), round(p.y, 4)) != (0.0, 0.0):
                assert abs(np.dot([np.cos(p.rz), np.sin(p.rz)], cell_and_bar(p)[1])) < 0.2
    deep, shallow = ([a.z for a in plan if isinstance(a, Press)] for plan in (plans[1], plans[0]))
    assert np.allclose(np.array(shallow) - np.array(deep), PASS_DEEPER[1] - PASS_DEEPER[0])


def test_the_join_pass_joins_an_x_and_brings_it_closer_to_its_goal():
    """Made in the ci world, the pass leaves the X's nine placed balls in fewer pieces (the simulator's
    coupling link) and closer to the smooth goal than placed."""
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.pieces import count_pieces
    from pipeline.runner.oracle import goal_tops, join_passes
    from pipeline.world.actions import execute, record_of
    from pipeline.world.coupling import coupling_link
    from pipeline.world.limits import world_limits

    world, cells, goal = _x_world_and_goal()
    link = coupling_link(world.config)
    placed = np.asarray(world.particles(), np.float64)
    assert count_pieces(placed, link, 40) == 9
    for action in join_passes(placed, goal, goal_tops(goal), cells, world.config, world_limits(world))[0]:
        execute(world, record_of(action))
    after = np.asarray(world.particles(), np.float64)
    assert count_pieces(after, link, 40) < 9
    assert chamfer(after, goal) < 0.9 * chamfer(placed, goal)


def test_an_oracle_plan_rest_is_read_back_from_its_step_record():
    """What an interrupted oracle still has to make of its plan: the records in "then", or the one press of
    a trial recorded before whole-shape passes."""
    from pipeline.runner.oracle import planned_rest
    from pipeline.world.actions import record_of
    from pipeline.world.base import Grasp, Press

    rest = [Grasp(0.0, 0.01, 0.011, 0.3, 0.008), Press(0.01, 0.0, 0.006, -0.2)]
    assert planned_rest({"kind": "grasp", "then": [record_of(a) for a in rest]}) == rest
    assert planned_rest({"kind": "grasp", "then": rest[1].to_dict()}) == [rest[1]]
    assert planned_rest({"kind": "press"}) == []


def test_the_oracle_counts_a_smooth_goal_as_one_piece_at_every_preset():
    """The oracle's topology term counts the clay's pieces beyond the goal's: at `default` (3.2 mm link) the
    pyramid's and the pottery's goal clouds hold stray samples a link from the rest, which are no pieces."""
    from pipeline.prior import shape_prior
    from pipeline.prior.goal import goal_for
    from pipeline.runner.oracle import SearchObjective
    from pipeline.world.config import load_preset

    for preset in ("ci", "default"):
        cfg = load_preset(preset, {})
        for shape in ("pyramid", "pottery", "column", "X"):
            cells = shape_prior(shape, seed=0).cells()
            assert SearchObjective(goal_for(shape, cells).cloud, cfg).goal_pieces == 1, (preset, shape)


def test_an_oracle_killed_inside_its_join_pass_resumes_inside_it(tmp_path):
    """The X's oracle chooses the join pass at its first refinement step at `ci` (its budget holds the pass's
    17 actions: a plan longer than the steps left is not tried); killed after the pass's second action, the
    resumed trial makes the rest of the pass, and equals the uninterrupted trial."""
    cfg = TrialConfig(prompt="X", seed=0, preset="ci", source="oracle", max_refine_steps=17, render_cameras=("iso",))
    assert run_trial(cfg, tmp_path / "whole")["status"] == "done"
    steps = TrialReader(tmp_path / "whole").steps()
    first = steps[9].action
    assert first.get("join_pass") == 17 and len(first["then"]) == 16 and len(steps) == 9 + 17
    assert [len(s.action["then"]) for s in steps[10:13]] == [len(first["then"]) - k for k in (1, 2, 3)]
    made = []

    def kill_after_two(i, info):
        if info["kind"] != "place":
            made.append(i)
            if len(made) == 2:
                raise Killed()

    with pytest.raises(Killed):
        run_trial(cfg, tmp_path / "cut", on_step=kill_after_two)
    assert len(TrialReader(tmp_path / "cut").steps()) == 11
    assert run_trial(config_of_trial(tmp_path / "cut"), tmp_path / "cut", resume=True)["status"] == "done"
    a, b = _digest(tmp_path / "whole"), _digest(tmp_path / "cut")
    assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k] and not k.endswith(".png")] == []


def test_oracle_candidates_shorten_a_bar_that_runs_past_its_goal_at_both_ends():
    """A line of balls is longer than its smooth goal: along the bar the fingertips close on the goal's run
    (to the largest d the bounds allow), ranked with the squeezes across it, not below them."""
    from pipeline.common.seeding import make_rng
    from pipeline.runner.oracle import candidate_grasps
    from pipeline.world.base import ACTION_BOUNDS

    rng = np.random.default_rng(0)
    clay = rng.uniform([-0.0315, -0.0075, 0.0], [0.0315, 0.0075, 0.010], size=(6000, 3))  # 63 mm bar
    g = np.arange(-0.0275, 0.02751, 0.00125)
    X, Y, Z = np.meshgrid(g, np.arange(-0.0068, 0.00681, 0.00125), np.arange(0.0, 0.01001, 0.00125), indexing="ij")
    goal = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)  # 55 mm long, 13.6 mm wide
    cands = candidate_grasps(clay, goal, 8, {"z_min": 0.01, "d_max": 0.08}, make_rng(0, "t"), cells=[[2, 2, 0]])
    along = [c for c in cands if abs(np.cos(c.rz)) > 0.99]
    assert along, [(round(c.rz, 2), round(c.d, 4)) for c in cands]
    assert abs(along[0].d - ACTION_BOUNDS["d"][1]) < 1e-9 and abs(along[0].x) < 0.002
    assert cands.index(along[0]) <= 1  # first or second at the one place: with the squeeze across the bar


def test_the_oracle_tries_no_plan_longer_than_the_steps_left(tmp_path):
    """With one refinement step the X's oracle makes a single action, not the first action of its join pass
    or of a squeeze-and-press pair that the budget would cut short."""
    cfg = TrialConfig(prompt="X", seed=0, preset="ci", source="oracle", max_refine_steps=1, render_cameras=("iso",))
    assert run_trial(cfg, tmp_path / "t")["status"] == "done"
    last = TrialReader(tmp_path / "t").steps()[-1].action
    assert last["kind"] in ("grasp", "press") and "then" not in last and "join_pass" not in last
