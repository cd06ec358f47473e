"""The pipeline sculptor (the paper's method), registered as source 'pipeline'.

plan (Algorithm 1, the trial's reasoner) -> goal.ply (for evaluation; the reasoner never sees it) ->
place the balls -> refine: sub-goal (LLM) -> one action for it (a press for 'flatten' where the world
can press, else a grasp from the action model or the grasp rule, checked against the change; with the
effect model, the first the model predicts closer, or the best of the answer's: TrialConfig.subgoal_choice,
effect_target, effect_min_gain) -> observe, until the sub-goal role says done or ``max_refine_steps``.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from pipeline.common.io import read_json
from pipeline.trial import TrialWriter, layout

from .config import TrialConfig
from .stages import Decision, TrialFailed, cluster_now, coarse_stage, refine_stage
from .steps import Timings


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


PRESS_DEEPER = 0.003  # m: with the effect model, the press rule's press is also tried this much lower
MAX_SUBGOAL_ASKS = 3  # sub-goal requests per iteration while the robot cannot make what is proposed


def sculpt_pipeline(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    """Plan, place, then refine by the reasoner's sub-goals and one checked action each (module docstring)."""
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import apply_modification
    from pipeline.subgoal import generate_subgoal
    from pipeline.roles.forms import PromptDoesNotFit
    from pipeline.subgoal.grasp_check import OPEN_WIDTH, PLATE, check_grasp, squeeze_whole_run
    from pipeline.subgoal.grasp_rule import grasp_for
    from pipeline.subgoal.press_rule import press_for_flatten
    from pipeline.subgoal.search import expected_effect
    from pipeline.world.base import PRESS_BOUNDS, Press, wrap_rz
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
    press_predictor = None
    clay = None

    def press_model():
        nonlocal press_predictor
        if press_predictor is None:
            from pipeline.action_model.policy import PressPredictor

            press_predictor = PressPredictor.from_checkpoint(cfg.press_model)
        return press_predictor

    def grasp_model():
        nonlocal predictor
        if predictor is None:  # loaded on the first grasp: a trial of presses alone needs no torch
            from pipeline.action_model.policy import GraspPredictor

            predictor = GraspPredictor.from_checkpoint(cfg.action_model)
        return predictor

    shape_goal = None

    def smooth_goal():
        """The prior's smooth shape (pipeline.prior.goal) for the planned cells, made once."""
        nonlocal shape_goal
        from pipeline.prior.goal import goal_for

        if shape_goal is None:
            shape_goal = goal_for(cfg.prompt, plan["cells"], prior=cfg.prior, seed=cfg.seed)
        return shape_goal

    def shape_target() -> np.ndarray:
        """The smooth shape's visible surface aligned to the clay as perceived now (pipeline.prior.align): what
        the effect model's predictions are scored on."""
        from pipeline.prior.align import align_template

        return align_template(smooth_goal().surface, clay)[0]

    def solid_target(m) -> np.ndarray:
        """The smooth shape as a solid aligned to the effect model's clay: what its predictions are scored on
        with ``effect_target='solid'``."""
        from pipeline.prior.align import align_template

        return align_template(smooth_goal().cloud, m.particles)[0]

    def pieces_apart(view, target) -> str | None:
        """Why the effect model is not used now, or None: while the perceived clay (the reasoner's view of it,
        ``view`` (K, L, 3), as the rule reasoner counts its pieces) is in more pieces than the shape
        (``target``), the model's fill, which closes gaps narrower than its dilation, cannot judge a join."""
        from pipeline.subgoal.search import PieceCounter

        have, want = PieceCounter(view)(view), PieceCounter(target)(target)
        if have <= want:
            return None
        return (f"not used: the clay is in {have} pieces, the shape in {want} (the model's fill closes the gaps "
                f"between them); the geometric check alone")

    def balls_unworked(view) -> str | None:
        """Why the effect model is not used now, or None: while balls of the shape's bars are still as placed
        (pipeline.subgoal.join.unworked_balls, on the reasoner's view), the squeezes that lengthen them raise the
        clay, so the model would refuse the join pass the seams need."""
        from pipeline.subgoal.join import unworked_balls

        left = unworked_balls(view, smooth_goal().cloud, plan["cells"])
        if not left:
            return None
        return (f"not used: {len(left)} ball(s) of the shape's bars still as placed (a squeeze that lengthens one "
                f"raises the clay, which the model would refuse); the geometric check alone")

    # this iteration's: the shape target the model scores on, and why the model is not used (None: it is)
    judging: dict = {"target": None, "not_used": None}

    model = None  # the effect model (pipeline.subgoal.effect_model), loaded on the first sub-goal

    def effect_model():
        nonlocal model
        if model is None and cfg.effect_model:
            from pipeline.subgoal.effect_model import EffectModel
            from pipeline.world.config import load_preset

            world_cfg = load_preset(cfg.preset, dict(cfg.world))
            model = EffectModel(world_cfg, len(plan["cells"]) * world_cfg.particles_per_ball, seed=cfg.seed)
        return model

    def model_judges() -> bool:
        return effect_model() is not None and not judging["not_used"]

    def candidates_for(mod, clusters) -> tuple[list[tuple[object, dict]], list[dict]]:
        """The actions that could make one modification (presses for 'flatten' where the world can press;
        else grasps from the sources ``cfg.grasps`` names that pass the geometric check), and the rejected;
        where the effect model judges, the variants it chooses among as well."""
        judged = model_judges()
        goal = apply_modification(clusters, mod)
        c = int(mod.cluster)
        if mod.function == "flatten" and rec.world.can_press:
            out = []
            if cfg.press_source != "rule" and cfg.press_model:  # 'model_and_rule' without a model: the rule
                with timings.stage("action_model"):
                    out.append((press_model().predict_press(clusters, goal, c), {"chosen_by": "press model"}))
                if cfg.press_source == "model":
                    return out, []
            press = press_for_flatten(clusters, goal, c, clay=clay)
            if out and not judged:  # without the effect model the model's press is made
                return out, []
            out.append((press, {"chosen_by": "press rule (pipeline.subgoal.press_rule)"}))
            if judged:  # the pad turned a quarter, and deeper: the model tells which is better
                for turn, deeper in ((1, 0.0), (0, PRESS_DEEPER), (1, PRESS_DEEPER)):
                    z = max(press.z - deeper, PRESS_BOUNDS["z"][0])
                    alt = Press(press.x, press.y, z, wrap_rz(press.rz + turn * math.pi / 2))
                    what = ", ".join(w for w in ("pad turned 90 degrees" if turn else "",
                                                 f"{deeper * 1000:.0f} mm deeper" if deeper else "") if w)
                    out.append((alt, {"chosen_by": f"press rule, {what} (pipeline.subgoal.press_rule)"}))
            return out, []
        # checked against what the change asks of the clay (volume kept: a lengthening narrows it across)
        effect = expected_effect(clusters[c], mod)
        out, tried = [], []
        for source in (("model", "rule") if cfg.grasps == "model_or_rule" else (cfg.grasps,)):
            with timings.stage("action_model" if source == "model" else "grasp_rule"):
                if source == "rule":
                    grasp, by = grasp_for(mod, clusters[c], goal[c], limits.get("z_min") or 0.0), "grasp rule"
                else:
                    grasp, by = grasp_model().predict_grasp(clusters, goal, c), "action model"
                grasp = clamp_grasp(grasp, limits)[0]
            # with the effect model, the model judges what the plates sweep around the cluster
            why = check_grasp(grasp, clusters[c], effect, clay=None if judged else clay, plate=plate,
                              open_width=open_width)
            if why is None:
                out.append((grasp, {"chosen_by": f"{by} (checked: pipeline.subgoal.grasp_check)"}))
                if not judged:
                    break  # without the model the first grasp that passes the check is taken
                whole = squeeze_whole_run(grasp, clusters[c], clay, plate=plate, open_width=open_width)
                if whole is not None:  # the same squeeze on all the clay between the plates (a tower's layer)
                    out.append((clamp_grasp(whole, limits)[0],
                                {"chosen_by": f"{by}, widened to the clay the plates sweep "
                                              "(pipeline.subgoal.grasp_check.squeeze_whole_run)"}))
            else:
                tried.append({"grasp": grasp.to_dict(), "chosen_by": by, "reason": why})
        return out, tried

    def action_for(mod, clusters, step: int) -> tuple[object, dict]:
        """The action for one modification, or (None, why) when none can make the change: without the effect
        model the first candidate that passes the geometric check; with it, the candidate the model predicts
        brings the clay closest to the sub-goal, if that is closer by MIN_GAIN."""
        out, tried = candidates_for(mod, clusters)
        if not out:
            return None, ({**tried[-1], "rejected_grasps": tried} if len(tried) > 1 else tried[-1])
        if not model_judges():
            action, info = out[0]
            info = {**info, **({"effect_model": judging["not_used"]} if judging["not_used"] else {})}
            return action, ({**info, "rejected_grasps": tried} if tried else info)
        from pipeline.common.errors import InputError
        from pipeline.subgoal.effect_model import MIN_GAIN, MIN_GAIN_SOLID
        from pipeline.world.sim import SimulationDiverged

        m = effect_model()
        with timings.stage("effect_model"):
            if m.loaded_step != step:
                m.load(clay, step)
            if not m.ready:
                action, info = out[0]  # too little of the clay seen to fill it: the geometric check alone
                return action, {**info, "effect_model": f"unavailable: the perceived shell filled "
                                                        f"{m.filled_share:.0%} of the clay's volume"}
            if cfg.effect_target == "solid":
                if judging.get("solid_step") != step:
                    judging["solid"], judging["solid_step"] = solid_target(m), step
                score = lambda a: m.score_solid(a, judging["solid"])  # noqa: E731
            else:
                score = lambda a: m.score(a, judging["target"])  # noqa: E731
            scored = []
            for action, info in out:
                try:
                    scored.append((score(action), action, info))
                except (InputError, SimulationDiverged) as e:
                    tried.append({"action": action.to_dict(), "chosen_by": info["chosen_by"],
                                  "reason": f"the effect model could not simulate it: {e}"})
        if not scored:
            return None, {**tried[-1], "rejected_grasps": tried}
        best = min(scored, key=lambda t: t[0].after)
        predictions = [{"chosen_by": i["chosen_by"], **s.to_dict()} for s, _, i in scored]
        min_gain = cfg.effect_min_gain
        if min_gain is None:
            min_gain = MIN_GAIN_SOLID if cfg.effect_target == "solid" else MIN_GAIN
        if best[0].gain < min_gain:
            return None, {"chosen_by": best[2]["chosen_by"], "action": best[1].to_dict(),
                          "reason": f"the effect model predicts no candidate brings the clay closer to the shape "
                                    f"(best {best[0].before * 1000:.2f} -> {best[0].after * 1000:.2f} mm)",
                          "effect_model": predictions}
        return best[1], {**best[2], "effect_model": predictions, **({"rejected_grasps": tried} if tried else {})}

    def predicted_after(info: dict) -> float:
        """The effect model's predicted distance (mm) after an accepted action (the candidate it made)."""
        from pipeline.subgoal.effect_model import made_candidate

        made = made_candidate(info.get("effect_model"))
        return made["after_mm"] if made else math.inf

    last: dict = {}  # the modification acted on at the previous iteration, its sub-goal cluster and distance

    def decide(it: int, obs) -> Decision:
        nonlocal clay
        per = obs.perceived
        clusters = np.asarray(per.clusters)
        clay = np.asarray(per.clay)
        if cfg.effect_model:
            judging["target"] = shape_target()
            view = np.asarray(per.clusters_llm)
            judging["not_used"] = pieces_apart(view, judging["target"]) or balls_unworked(view)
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
            made = []  # (modification, action, info) the robot can make, in the answer's order
            for mod in sub.modifications:
                action, info = action_for(mod, clusters, it)
                if action is None:
                    unavailable.append(mod.to_dict())
                    rejected.append({"modification": mod.to_dict(), **info})
                    writer.event("action_rejected", iteration=it, modification=mod.to_dict(), **info)
                    continue
                made.append((mod, action, info))
                if cfg.subgoal_choice == "first" or not model_judges():
                    break
            if made:
                mod, action, info = min(made, key=lambda m: predicted_after(m[2])) if len(made) > 1 else made[0]
                if len(made) > 1:
                    info = {**info, "chosen_among": [{"modification": m.to_dict(), "predicted_after_mm":
                                                      predicted_after(i)} for m, _, i in made]}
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
