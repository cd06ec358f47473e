"""One full text-to-3D trial (the paper's Methodology) written step by step into a trial directory.

plan (Algorithm 1) -> goal.ply (for evaluation; the reasoner never sees it) -> place the balls ->
observe -> refine: sub-goal (LLM) -> one action for it (a grasp from the action model; a press for
'flatten' where the world can press) -> observe, until the sub-goal role says done or
``max_refine_steps``. ``resume=True`` on a replayable world (the simulator) re-executes the finished
steps' recorded actions on a fresh world (it is deterministic for its seed, and every random stream
is consumed in the same order), then goes on exactly where the trial stopped; on a world that cannot
be replayed (a robot) it goes on from the world as it stands and the last step's recorded capture.
"""

from __future__ import annotations

import re
from pathlib import Path
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pipeline.common.config import to_dict
from pipeline.common.errors import InputError
from pipeline.common.io import read_json
from pipeline.llm.guard import BackendUnavailable
from pipeline.trial import TrialReader, TrialWriter, layout

from .config import TrialConfig
from .steps import StepRecorder, Timings, recorded_actions


class TrialFailed(RuntimeError):
    """The trial cannot go on (LLM failed every retry, simulation diverged...); the reason is recorded."""


def shape_name(prompt: str) -> str:
    """The shape word(s) of a prompt, used in CLIP templates: 'a tall line' -> 'tall line', 'X' -> 'X'."""
    text = prompt.strip().rstrip(".")
    return re.sub(r"^(an?|the)\s+", "", text, flags=re.I) or text


def _open_writer(cfg: TrialConfig, out: Path, resume: bool) -> TrialWriter:
    if resume:
        writer = TrialWriter.resume(out)
        stored = writer.meta().get("config", {})
        diff = cfg.differences(stored) if stored else []
        if diff:
            raise InputError(f"resume with a different config (fields {', '.join(diff)}); "
                             "resume takes the trial's own config", file=str(out / layout.TRIAL_JSON))
        return writer
    return TrialWriter.create(out, prompt=cfg.prompt, seed=cfg.seed, config=to_dict(cfg), source=cfg.source,
                              shape=shape_name(cfg.prompt),
                              backends={"world": "sim", "llm": cfg.llm, "prior": cfg.prior,
                                        "action_model": cfg.action_model or ""})


def config_of_trial(out: str | Path) -> TrialConfig:
    """The TrialConfig stored in a trial's trial.json (what `sculpt run --resume` continues with)."""
    from pipeline.common.config import from_dict

    meta = read_json(Path(out) / layout.TRIAL_JSON)
    return from_dict(TrialConfig, meta.get("config", {}), source=str(Path(out) / layout.TRIAL_JSON))


def make_world(cfg: TrialConfig):
    """The clay world of a trial, from the world registry by ``cfg.world_backend`` ('sim' or a robot's)."""
    from pipeline.world.base import make_world as make

    return make(cfg.world_backend, preset=cfg.preset, seed=cfg.seed, overrides=dict(cfg.world))


def _iterations(writer: TrialWriter) -> list[dict]:
    """The 'refine' events of a trial so far: one per finished refinement iteration."""
    return [e for e in TrialReader(writer.root).events() if e.get("kind") == "refine"]


def run_trial(cfg: TrialConfig, out: str | Path, *, resume: bool = False,
              on_step: Callable[[int, dict], None] | None = None) -> dict:
    """Run (or resume) one trial into ``out``; returns trial.json's final contents.

    A trial whose reasoner fails every retry or whose simulation diverges ends with status 'failed'
    and its reason; every step written so far stays intact. A second process on the same folder
    raises pipeline.trial.lock.TrialBusy and writes nothing.
    """
    from pipeline.trial.lock import trial_lock

    cfg.validate()
    out = Path(out)
    if resume and (out / layout.TRIAL_JSON).is_file() and read_json(out / layout.TRIAL_JSON).get("status") == "done":
        return read_json(out / layout.TRIAL_JSON)  # nothing left to do; a finished trial is never rewritten
    if cfg.source == "pipeline":  # no key, no server, no model file: exit 2 before any world runs
        from pipeline.llm import preflight

        preflight(cfg.llm, **cfg.llm_options)
    if needs_template(cfg):
        from pipeline.prior import check_prompt

        check_prompt(cfg.prompt, cfg.prior, cfg.nearest)  # a prompt the library has no shape for: exit 2 here
    with trial_lock(out):  # one writer per trial folder (TrialBusy for a second one)
        return _run_locked(cfg, out, resume, on_step)


def needs_template(cfg: TrialConfig) -> bool:
    """Whether the trial plans from the shape prior alone: the oracle without a goal file of its own, and
    the pipeline with the rule-based reasoner (an LLM plans the prompt itself, or asks the prior later)."""
    return (cfg.source == "oracle" and not cfg.goal_file) or (cfg.source == "pipeline" and cfg.llm == "rule")


def _run_locked(cfg: TrialConfig, out: Path, resume: bool, on_step) -> dict:
    writer = _open_writer(cfg, out, resume)
    timings = Timings(dict(writer.meta().get("timings") or {}) if resume else {})
    try:
        if cfg.source == "oracle":
            from .oracle import sculpt_oracle

            sculpt_oracle(cfg, writer, timings, on_step=on_step)
        else:
            _sculpt_pipeline(cfg, writer, timings, on_step=on_step)
    except (TrialFailed, BackendUnavailable) as e:  # recorded, steps kept; resume once the backend answers
        writer.event("error", reason=str(e))
        writer.set_status("failed", reason=str(e), timings=timings.seconds)
        return writer.meta()
    except Exception as e:  # a diverged simulation or a bug: record it, keep the steps
        from pipeline.world.mpm import SimulationDiverged

        reason = f"{type(e).__name__}: {e}"
        writer.event("error", reason=reason)
        writer.set_status("failed", reason=reason, timings=timings.seconds)
        if isinstance(e, (SimulationDiverged, InputError)):
            return writer.meta()
        raise
    writer.set_status("done", timings=timings.seconds)
    return writer.meta()


def _llm_logger(writer: TrialWriter) -> Callable[[dict], None]:
    def log(record: dict) -> None:
        record = dict(record)
        writer.event("llm", **{("role_" if k == "kind" else k): v for k, v in record.items()})

    return log


def make_backend_for(cfg: TrialConfig, writer: TrialWriter):
    """The trial's reasoner, with a reply cache inside the trial so the trial replays without the model."""
    from pipeline.llm import make_backend

    options = dict(cfg.llm_options)
    options.setdefault("cache_dir", str(writer.root / "llm_cache"))
    if cfg.llm == "rule":
        options.setdefault("prior", cfg.prior)
        options.setdefault("seed", cfg.seed)
    return make_backend(cfg.llm, **options)


def guarded_backend_for(cfg: TrialConfig, writer: TrialWriter):
    """The trial's reasoner (make_backend_for) guarded: a backend that stops answering fails the trial
    (pipeline.llm.guard.BackendUnavailable), or with ``cfg.llm_fallback`` the rule-based reasoner answers."""
    from pipeline.llm.guard import guarded

    return guarded(make_backend_for(cfg, writer), cfg.llm_fallback, prior=cfg.prior, seed=cfg.seed,
                   cache_dir=str(writer.root / "llm_cache"))


def get_plan(cfg: TrialConfig, writer: TrialWriter, backend, timings: Timings) -> dict:
    """plan.json of the trial: read when resuming, else made by Algorithm 1 and written."""
    from pipeline.planner import PlannerConfig, plan

    path = writer.root / layout.PLAN_JSON
    if path.exists():
        return read_json(path)
    with timings.stage("planning"):
        result = plan(cfg.prompt, backend, PlannerConfig(prior=cfg.prior, seed=cfg.seed, nearest=cfg.nearest),
                      log=_llm_logger(writer))
    writer.write_plan(result)
    if not result["cells"]:
        raise TrialFailed(f"the planner placed no cells ({result.get('stopped', 'no reason given')})")
    return result


@dataclass
class Decision:
    """What a sculptor decides at one refinement iteration: 'act' (with the action, a Grasp or a Press,
    and details to record in action.json), 'done' or 'failed' (with a reason)."""

    outcome: str
    action: object = None
    details: dict = field(default_factory=dict)
    reason: str | None = None
    goal_cluster: np.ndarray | None = None  # (P, 3) the sub-goal of the acted-on cluster, if there is one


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
            if d.goal_cluster is not None:
                now = cluster_now(obs.perceived, int(d.details["cluster"]))
                after["cd_to_subgoal_after"] = float(chamfer(obs.perceived.clusters[now], d.goal_cluster))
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


MAX_SUBGOAL_ASKS = 3  # sub-goal requests per iteration while the robot cannot make what is proposed


def _sculpt_pipeline(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import apply_modification
    from pipeline.subgoal import generate_subgoal
    from pipeline.llm.forms import PromptDoesNotFit
    from pipeline.subgoal.grasp_check import OPEN_WIDTH, PLATE, check_grasp
    from pipeline.subgoal.grasp_rule import grasp_for
    from pipeline.subgoal.press_rule import press_for_flatten
    from pipeline.subgoal.search import expected_effect
    from pipeline.world.limits import clamp_grasp, world_limits

    from .goal import trial_goal

    backend = guarded_backend_for(cfg, writer)
    plan = get_plan(cfg, writer, backend, timings)
    trial_goal(cfg, writer, plan["cells"])  # for evaluation only: the reasoner never sees it
    rec = coarse_stage(cfg, writer, timings, plan["cells"], on_step)
    limits = world_limits(rec.world)
    gripper_cfg = getattr(getattr(rec.world, "config", None), "gripper", None)  # a robot without one: the check's
    plate = (gripper_cfg.plate_width, gripper_cfg.plate_height) if gripper_cfg is not None else PLATE
    open_width = gripper_cfg.open_width if gripper_cfg is not None else OPEN_WIDTH
    predictor = None
    clay = None

    def grasp_model():
        nonlocal predictor
        if predictor is None:  # loaded on the first grasp: a trial of presses alone needs no torch
            from pipeline.action_model.policy import GraspPredictor

            predictor = GraspPredictor.from_checkpoint(cfg.action_model)
        return predictor

    def action_for(mod, clusters) -> tuple[object, dict]:
        """The action for one modification (a press for 'flatten' where the world can press, else a checked
        grasp from the source ``cfg.grasps`` names), or (None, why) when no grasp can make the change."""
        goal = apply_modification(clusters, mod)
        c = int(mod.cluster)
        if mod.function == "flatten" and rec.world.can_press:
            return press_for_flatten(clusters, goal, c, clay=clay), {"chosen_by": "press rule (pipeline.subgoal.press_rule)"}
        # checked against what the change asks of the clay (volume kept: a lengthening narrows it across)
        effect = expected_effect(clusters[c], mod)
        tried: list[dict] = []
        for source in (("model", "rule") if cfg.grasps == "model_or_rule" else (cfg.grasps,)):
            with timings.stage("action_model" if source == "model" else "grasp_rule"):
                if source == "rule":
                    grasp, by = grasp_for(mod, clusters[c], goal[c], limits.get("z_min") or 0.0), "grasp rule"
                else:
                    grasp, by = grasp_model().predict_grasp(clusters, goal, c), "action model"
                grasp = clamp_grasp(grasp, limits)[0]
            why = check_grasp(grasp, clusters[c], effect, clay=clay, plate=plate, open_width=open_width)
            if why is None:
                info = {"chosen_by": f"{by} (checked: pipeline.subgoal.grasp_check)"}
                return grasp, ({**info, "rejected_grasps": tried} if tried else info)
            tried.append({"grasp": grasp.to_dict(), "chosen_by": by, "reason": why})
        return None, {**tried[-1], "rejected_grasps": tried} if len(tried) > 1 else tried[-1]

    last: dict = {}  # the modification acted on at the previous iteration, its sub-goal cluster and distance

    def decide(it: int, obs) -> Decision:
        nonlocal clay
        per = obs.perceived
        clusters = np.asarray(per.clusters)
        clay = np.asarray(per.clay)
        unavailable: list[dict] = []
        rejected: list[dict] = []
        if last:  # an action that left its cluster no closer to its sub-goal is not asked for again at once
            now = cluster_now(per, last["cluster"])
            if float(chamfer(clusters[now], last["goal"])) >= last["before"]:
                unavailable.append({**last["modification"], "cluster": now})
                writer.event("modification_ineffective", iteration=it, modification=unavailable[-1],
                             reason="its action left the cluster no closer to the sub-goal")
            last.clear()
        for _ in range(MAX_SUBGOAL_ASKS):
            with timings.stage("subgoals"):
                try:
                    sub = generate_subgoal(cfg.prompt, clusters, backend, clusters_llm=per.clusters_llm,
                                           unavailable=unavailable, log=_llm_logger(writer))
                except PromptDoesNotFit as e:  # the backend's context cannot hold the clay in any form
                    raise TrialFailed(str(e)) from None
            if not sub.ok:
                return Decision("failed", reason=sub.reply.get("reason"))
            if sub.done or not sub.modifications:
                why = sub.reply.get("answer_reason") or "no modification proposed"
                return Decision("done", reason=why, details={"rejected": rejected})
            for mod in sub.modifications:
                action, info = action_for(mod, clusters)
                if action is None:
                    unavailable.append(mod.to_dict())
                    rejected.append({"modification": mod.to_dict(), **info})
                    writer.event("action_rejected", iteration=it, modification=mod.to_dict(), **info)
                    continue
                c = int(mod.cluster)
                goal = apply_modification(clusters, mod)[c]
                details = {"cluster": c, "modification": mod.to_dict(), "subgoal": sub.to_dict(),
                           "cd_to_subgoal_before": float(chamfer(clusters[c], goal)), "rejected": rejected, **info}
                last.update(cluster=c, modification=mod.to_dict(), goal=goal,
                            before=details["cd_to_subgoal_before"])
                return Decision("act", action, details, goal_cluster=goal)
        return Decision("done", reason=f"the robot cannot make any of the {len(rejected)} modifications proposed "
                                       f"in {MAX_SUBGOAL_ASKS} requests", details={"rejected": rejected})

    refine_stage(cfg, writer, rec, decide, on_step)
