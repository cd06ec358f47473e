"""The stages every sculptor of a simulated (or robot) trial shares, and the types they exchange.

coarse_stage: the world with the finished steps restored, then the plan's balls placed; refine_stage:
refinement iterations, each one action chosen by the sculptor's ``decide`` (a Decision), until it says
done or ``max_refine_steps``, then final/. A sculptor that cannot go on raises TrialFailed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pipeline.common.errors import InputError
from pipeline.trial import TrialReader, TrialWriter

from .config import TrialConfig
from .steps import StepRecorder, Timings, recorded_actions


class TrialFailed(RuntimeError):
    """The trial cannot go on (LLM failed every retry, simulation diverged...); the reason is recorded."""


@dataclass
class Decision:
    """What a sculptor decides at one refinement iteration: 'act' (with the action, a Grasp or a Press,
    and details to record in action.json), 'done' or 'failed' (with a reason)."""

    outcome: str
    action: object = None
    details: dict = field(default_factory=dict)
    reason: str | None = None
    goal_cluster: np.ndarray | None = None  # (P, 3) the sub-goal of the acted-on cluster (or region), if there is one


def make_world(cfg: TrialConfig):
    """The clay world of a trial, from the world registry by ``cfg.world_backend`` ('sim' or a robot's)."""
    from pipeline.world.base import make_world as make

    return make(cfg.world_backend, preset=cfg.preset, seed=cfg.seed, overrides=dict(cfg.world))


def _iterations(writer: TrialWriter) -> list[dict]:
    """The 'refine' events of a trial so far: one per finished refinement iteration."""
    return [e for e in TrialReader(writer.root).events() if e.get("kind") == "refine"]


def _last_recorded_observation(writer: TrialWriter):
    """The last finished step's capture and perception, from its files (resuming a world that cannot be
    replayed: the robot's clay is as it stands, and this is what was last seen of it)."""
    from pipeline.perception import Perceived

    from .steps import Observation

    steps = TrialReader(writer.root).steps()
    if not steps:
        return None
    points, colors = steps[-1].cloud()
    clusters = steps[-1].clusters()
    if clusters is None:
        raise InputError("the last step has no clusters.npz, so a world that cannot be replayed cannot resume "
                         "from it", file=str(steps[-1].path))
    colors = colors if colors is not None else np.zeros_like(points)
    return Observation(points, colors, Perceived.from_npz_dict(clusters))


def coarse_stage(cfg: TrialConfig, writer: TrialWriter, timings: Timings, cells: list, on_step=None) -> StepRecorder:
    """The world with the finished steps restored, then the remaining cells of ``cells`` placed.

    A replayable world is fresh and the finished steps' actions are re-executed; any other world is taken
    as it stands, with the last recorded observation as the current one."""
    world = make_world(cfg)
    rec = StepRecorder(world, writer, cfg, timings)
    done = recorded_actions(writer.root)
    if world.replayable:
        for a in done:
            rec.replay(a)
    elif done:
        rec.last = _last_recorded_observation(writer)
        writer.event("resumed_without_replay", world=cfg.world_backend, completed_steps=len(done))
    rec.next_step = len(done)
    placed = sum(a["kind"] == "place" for a in done)
    for cell in cells[placed:]:
        rec.step(rec.next_step, {"kind": "place", "cell": [int(v) for v in cell]}, phase="placement")
        if on_step:
            on_step(rec.next_step, {"kind": "place"})
        rec.next_step += 1
    if rec.last is None:
        rec.observe()
    return rec


def refine_stage(cfg: TrialConfig, writer: TrialWriter, rec: StepRecorder,
                 decide: Callable[[int, object], Decision], on_step=None) -> None:
    """Refinement iterations until ``decide`` says done or ``max_refine_steps``; then final/.

    Each iteration leaves one 'refine' event (after its step folder is complete), which is how a
    resumed trial knows where it stopped.
    """
    from pipeline.geometry.distances import chamfer
    from pipeline.world.actions import record_of
    from pipeline.world.base import Grasp
    from pipeline.world.limits import clamp_grasp, world_limits

    history = _iterations(writer)
    failures = sum(h.get("outcome") == "failed" for h in history)
    if not any(h.get("outcome") == "done" for h in history):
        limits = world_limits(rec.world)
        for it in range(len(history), int(cfg.max_refine_steps)):
            d = decide(it, rec.last)
            if d.outcome == "failed":
                failures += 1
                writer.event("refine", iteration=it, outcome="failed", reason=d.reason)
                if failures >= cfg.max_failed_subgoals:
                    raise TrialFailed(f"the sub-goal step failed {failures} times: {d.reason}")
                continue
            if d.outcome == "done":
                writer.event("refine", iteration=it, outcome="done", reason=d.reason, **d.details)
                break
            action = clamp_grasp(d.action, limits)[0] if isinstance(d.action, Grasp) else d.action
            record = record_of(action)
            try:
                action.validate()
                obs = rec.step(rec.next_step, record, phase="refinement", iteration=it, **d.details)
            except InputError as e:  # the world refused the action before moving: nothing happened
                writer.event("refine", iteration=it, outcome="refused", primitive=record["kind"], reason=str(e))
                continue
            after = {k: d.details[k] for k in ("cluster", "cd_to_subgoal_before", "objective_before",
                                                "objective_expected") if k in d.details}
            if d.goal_cluster is not None:  # the region of the modified cluster(s) now, against its sub-goal
                acted = d.details["cluster"]
                now = [cluster_now(obs.perceived, int(c)) for c in (acted if isinstance(acted, list) else [acted])]
                region = np.concatenate([np.asarray(obs.perceived.clusters)[c] for c in now])
                after["cd_to_subgoal_after"] = float(chamfer(region, d.goal_cluster))
            writer.event("refine", iteration=it, outcome=record["kind"], step=rec.next_step, **after)
            if on_step:
                on_step(rec.next_step, {"kind": record["kind"]})
            rec.next_step += 1
    rec.finish()


def cluster_now(perceived, cluster: int) -> int:
    """The index, in this observation's ``perceived`` clusters, of the previous observation's cluster
    ``cluster`` (cluster indices may permute between steps: ``from_previous``)."""
    mapping = perceived.from_previous
    return int(mapping[cluster]) if mapping is not None else int(cluster)
