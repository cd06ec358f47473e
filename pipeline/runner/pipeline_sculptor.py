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
REGION_PRESSES = 3  # a flatten of several clusters: presses tried on this many of them (the highest above first)
SUBGOAL_REACHED = 0.25  # a sub-goal is reached when its region's distance to it is this share of the first


def excess_height(state: np.ndarray, goal: np.ndarray) -> float:
    """How far (m) a cluster (P, 3) stands above its flattened sub-goal (P, 3): the difference of their tops
    (pipeline.subgoal.search.top_height)."""
    from pipeline.subgoal.search import top_height

    return top_height(state) - top_height(goal)


MODEL_FORM = "paper"  # the sub-goal form the packaged action models were trained on (Table 1's modifications)


def trained_form_goal(clusters: np.ndarray, mod) -> np.ndarray | None:
    """The sub-goal (K, P, 3) of ``mod`` in the form the learned action models were trained on (MODEL_FORM:
    single clusters, the paper's one-axis modification), or None for a modification of several clusters,
    which they were not trained for."""
    from dataclasses import replace

    from pipeline.geometry.modify import apply_modification

    if len(mod.indices) > 1:
        return None
    return apply_modification(clusters, replace(mod, volume=MODEL_FORM))


def restored_pursuit(writer: TrialWriter) -> dict:
    """The pursuit (sculpt_pipeline) a resumed trial was in: from its last step, where the trial's last refine
    event is that step's action and the step pursued a sub-goal; the sub-goal region re-made from the clusters
    the pursuit's first action was decided on (the step before it) and that action's modification. {} else."""
    from pipeline.geometry.modify import Modification, modified_region
    from pipeline.trial import TrialReader

    reader = TrialReader(writer.root)
    refine = [e for e in reader.events() if e.get("kind") == "refine"]
    steps = reader.steps()
    if not refine or not steps or refine[-1].get("step") != steps[-1].index:
        return {}
    last = steps[-1].action
    pursuit = last.get("subgoal_pursuit")
    if not isinstance(pursuit, dict) or "modification" not in last:
        return {}
    by_index = {s.index: s for s in steps}
    first = steps[-1].index
    while by_index[first].action.get("subgoal_pursuit", {}).get("action", 1) > 1 and first - 1 in by_index:
        first -= 1
    base = by_index.get(first - 1)
    arrays = base.clusters() if base is not None else None
    if arrays is None:
        return {}
    start = Modification.from_record(by_index[first].action["modification"])
    base_clusters = np.asarray(arrays["clusters"])  # as decided: the same dtype
    model_goal = trained_form_goal(base_clusters, start)
    return {"mod": Modification.from_record(last["modification"]), "made": int(pursuit["action"]),
            "goal_region": modified_region(base_clusters, start),
            "model_goal_region": None if model_goal is None else model_goal[start.first],
            "first_before": float(by_index[first].action["cd_to_subgoal_before"]),
            "before": float(last["cd_to_subgoal_before"]), "subgoal": last.get("subgoal"),
            "asked_at": pursuit.get("asked_at"), "obs": None, **({"then": last["then"]} if last.get("then") else {})}


def sculpt_pipeline(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    """Plan, place, then refine by the reasoner's sub-goals and one checked action each (module docstring)."""
    from dataclasses import replace

    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import apply_modification, with_region
    from pipeline.subgoal import generate_subgoal
    from pipeline.subgoal.generator import SubgoalConfig
    from pipeline.roles.forms import PromptDoesNotFit
    from pipeline.subgoal.grasp_check import OPEN_WIDTH, PLATE, check_grasp, squeeze_whole_run
    from pipeline.subgoal.grasp_rule import grasp_for
    from pipeline.subgoal.press_rule import press_after_squeeze, press_for_flatten
    from pipeline.subgoal.search import expected_stack
    from pipeline.world.base import PRESS_BOUNDS, Grasp, Press, wrap_rz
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

    def candidates_for(mod, clusters, goal, model_goal) -> tuple[list[tuple[object, dict]], list[dict]]:
        """The actions that could make one modification toward the sub-goal ``goal`` (K, P, 3) (presses for
        'flatten' where the world can press; else grasps from the sources ``cfg.grasps`` names that pass the
        geometric check), and the rejected; where the effect model judges, the variants it chooses among as well.
        The learned models read ``model_goal`` (the sub-goal in the form they were trained on; None: a sub-goal
        they were not trained for, and the rules alone act). A modification of several clusters (a layer, a bar,
        the whole shape) is acted on as one region: a press on each of its clusters, the one standing highest
        above its sub-goal first, and a grasp of the region."""
        judged = model_judges()
        idx = mod.indices
        if mod.function == "flatten" and rec.world.can_press:
            out = []
            if cfg.press_source != "rule" and cfg.press_model and model_goal is not None:
                with timings.stage("action_model"):  # 'model_and_rule' without a model: the rule
                    out.append((press_model().predict_press(clusters, model_goal, idx[0]),
                                {"chosen_by": "press model"}))
                if cfg.press_source == "model":
                    return out, []
            if out and not judged:  # without the effect model the model's press is made
                return out, []
            members = sorted(idx, key=lambda c: -excess_height(clusters[c], goal[c]))
            for n, c in enumerate(members[:REGION_PRESSES]):
                press = press_for_flatten(clusters, goal, c, clay=clay)
                where = f" on cluster {c} of the region" if len(idx) > 1 else ""
                out.append((press, {"chosen_by": f"press rule{where} (pipeline.subgoal.press_rule)"}))
                if not judged:
                    break
                if n == 0:  # the pad turned a quarter, and deeper: the model tells which is better
                    for turn, deeper in ((1, 0.0), (0, PRESS_DEEPER), (1, PRESS_DEEPER)):
                        z = max(press.z - deeper, PRESS_BOUNDS["z"][0])
                        alt = Press(press.x, press.y, z, wrap_rz(press.rz + turn * math.pi / 2))
                        what = ", ".join(w for w in ("pad turned 90 degrees" if turn else "",
                                                     f"{deeper * 1000:.0f} mm deeper" if deeper else "") if w)
                        out.append((alt, {"chosen_by": f"press rule{where}, {what} (pipeline.subgoal.press_rule)"}))
            return out, []
        # checked against what the change asks of the clay (volume kept: a lengthening narrows it across)
        region = mod.region(clusters)
        effect = mod.region(goal) if mod.volume == "kept" else mod.region(expected_stack(clusters, mod))
        out, tried = [], []
        sources = ("model", "rule") if cfg.grasps == "model_or_rule" else (cfg.grasps,)
        if model_goal is None:  # a sub-goal the model was not trained for (several clusters): the rule's grasp
            sources = ("rule",)
        for source in sources:
            with timings.stage("action_model" if source == "model" else "grasp_rule"):
                if source == "rule":
                    grasp, by = grasp_for(mod, region, mod.region(goal), limits.get("z_min") or 0.0), "grasp rule"
                else:
                    grasp, by = grasp_model().predict_grasp(clusters, model_goal, idx[0]), "action model"
                grasp = clamp_grasp(grasp, limits)[0]
            # with the effect model, the model judges what the plates sweep around the cluster
            why = check_grasp(grasp, region, effect, clay=None if judged else clay, plate=plate,
                              open_width=open_width)
            if why is None:
                out.append((grasp, {"chosen_by": f"{by} (checked: pipeline.subgoal.grasp_check)"}))
                if not judged:
                    break  # without the model the first grasp that passes the check is taken
                whole = squeeze_whole_run(grasp, region, clay, plate=plate, open_width=open_width)
                if whole is not None:  # the same squeeze on all the clay between the plates (a tower's layer)
                    out.append((clamp_grasp(whole, limits)[0],
                                {"chosen_by": f"{by}, widened to the clay the plates sweep "
                                              "(pipeline.subgoal.grasp_check.squeeze_whole_run)"}))
            else:
                tried.append({"grasp": grasp.to_dict(), "chosen_by": by, "reason": why})
        return out, tried

    def action_for(mod, clusters, step: int, goal, model_goal, pairs: bool = False) -> tuple[object, dict]:
        """The action for one modification toward the sub-goal ``goal`` (K, P, 3), or (None, why) when none can
        make the change: without the effect model the first candidate that passes the geometric check; with it,
        the candidate the model predicts brings the clay closest to the shape, if that is closer by MIN_GAIN.
        With ``pairs`` (a volume-kept sub-goal that may take two more actions) each squeeze is also judged with
        the press that completes it (press_rule.press_after_squeeze); where the pair is predicted best, the
        squeeze is made and its info holds the press as ``then`` (the pursuit's next action)."""
        out, tried = candidates_for(mod, clusters, goal, model_goal)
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
            if pairs and rec.world.can_press:
                region_goal = mod.region(goal)
                out = out + [([a, press_after_squeeze(a, region_goal)],
                              {**i, "chosen_by": f"{i['chosen_by']}, then pressed down along it "
                                                 "(pipeline.subgoal.press_rule.press_after_squeeze)"})
                             for a, i in out if isinstance(a, Grasp)]
            scored = []
            for action, info in out:
                try:
                    scored.append((score(action), action, info))
                except (InputError, SimulationDiverged) as e:
                    first = action[0] if isinstance(action, list) else action
                    tried.append({"action": first.to_dict(), "chosen_by": info["chosen_by"],
                                  "reason": f"the effect model could not simulate it: {e}"})
        if not scored:
            return None, {**tried[-1], "rejected_grasps": tried}
        best = min(scored, key=lambda t: t[0].after)
        predictions = [{"chosen_by": i["chosen_by"], **s.to_dict()} for s, _, i in scored]
        min_gain = cfg.effect_min_gain
        if min_gain is None:
            min_gain = MIN_GAIN_SOLID if cfg.effect_target == "solid" else MIN_GAIN
        if best[0].gain < min_gain:
            first = best[1][0] if isinstance(best[1], list) else best[1]
            return None, {"chosen_by": best[2]["chosen_by"], "action": first.to_dict(),
                          "reason": f"the effect model predicts no candidate brings the clay closer to the shape "
                                    f"(best {best[0].before * 1000:.2f} -> {best[0].after * 1000:.2f} mm)",
                          "effect_model": predictions}
        made = best[1]
        extra = {"rejected_grasps": tried} if tried else {}
        if isinstance(made, list):  # a squeeze and the press after it: the squeeze now, the press next
            extra["then"] = made[1].to_dict()
            made = made[0]
        return made, {**best[2], "effect_model": predictions, **extra}

    def predicted_after(info: dict) -> float:
        """The effect model's predicted distance (mm) after an accepted action (the candidate it made)."""
        from pipeline.subgoal.effect_model import made_candidate

        made = made_candidate(info.get("effect_model"))
        return made["after_mm"] if made else math.inf

    # the sub-goal being pursued (up to cfg.subgoal_actions actions): its modification with the cluster indices of
    # the last decision, the sub-goal region (fixed when it was asked for), the actions made, the region's distance
    # to it when asked and before the last action, the ask's record, and the observation the last action was
    # decided on (the same one again: the world refused that action)
    pursuit: dict = restored_pursuit(writer)

    def pursue(it: int, obs, clusters, unavailable: list[dict]) -> Decision | None:
        """The next action toward the pursued sub-goal, or None (the pursuit ends: the action before it was
        refused or left the region no closer (then it is unavailable to the next ask), the sub-goal is reached,
        K actions are made, or no candidate is predicted to help)."""
        if not pursuit:
            return None
        per = obs.perceived
        if pursuit.get("obs") is obs:  # the world refused the last action: nothing changed
            pursuit.clear()
            return None
        idx = tuple(cluster_now(per, c) for c in pursuit["mod"].indices)
        mod = replace(pursuit["mod"], cluster=idx if isinstance(pursuit["mod"].cluster, tuple) else idx[0])
        merged = len(set(idx)) < len(idx)  # the region's clusters were re-perceived as fewer: it is not the region
        d = math.inf if merged else float(chamfer(mod.region(clusters), pursuit["goal_region"]))
        planned = pursuit.pop("then", None)
        if planned is not None and not merged:  # the press the squeeze was chosen with (judged together)
            info = {"chosen_by": "press after the squeeze before it, judged with it "
                                 "(pipeline.subgoal.press_rule.press_after_squeeze)",
                    "planned": "the press the effect model judged together with the squeeze before it"}
            return next_action(mod, d, obs, Press(**planned), info)
        if d >= pursuit["before"]:  # an action that left its region no closer is not asked for again at once
            unavailable.append(pursuit["mod"].to_dict() if merged else mod.to_dict())
            writer.event("modification_ineffective", iteration=it, modification=unavailable[-1],
                         reason="its action left the cluster no closer to the sub-goal")
            pursuit.clear()
            return None
        # the paper's one-axis forms are one action each (the paper's loop; the join pass squeezes each ball once)
        if (pursuit["made"] >= int(cfg.subgoal_actions) or d <= SUBGOAL_REACHED * pursuit["first_before"]
                or mod.volume == "paper"):
            pursuit.clear()
            return None
        as_floats = np.asarray(clusters, np.float64)
        goal = with_region(as_floats, mod, pursuit["goal_region"])
        model_goal = None
        if pursuit.get("model_goal_region") is not None:  # a single cluster's, in the models' trained form
            model_goal = with_region(as_floats, mod, pursuit["model_goal_region"])
        action, info = action_for(mod, clusters, it, goal, model_goal,
                                  pairs=can_pair(mod, it, pursuit["made"] + 1))
        if action is None:
            writer.event("subgoal_pursuit_ended", iteration=it, modification=mod.to_dict(),
                         reason=info.get("reason"))
            pursuit.clear()
            return None
        return next_action(mod, d, obs, action, info)

    def next_action(mod, d: float, obs, action, info: dict) -> Decision:
        """The pursuit's next action toward its sub-goal (``d``: the region's distance to it now), recorded as
        the next of its K; a squeeze judged with a press leaves that press as the pursuit's next."""
        made = pursuit["made"] + 1
        details = {"cluster": mod.to_dict()["cluster"], "modification": mod.to_dict(), "subgoal": pursuit["subgoal"],
                   "subgoal_pursuit": {"action": made, "of": int(cfg.subgoal_actions), "asked_at": pursuit["asked_at"]},
                   "cd_to_subgoal_before": d, "rejected": [], **info}
        pursuit.update(mod=mod, made=made, before=d, obs=obs, **({"then": info["then"]} if "then" in info else {}))
        return Decision("act", action, details, goal_cluster=pursuit["goal_region"])

    def can_pair(mod, it: int, action_number: int) -> bool:
        """Whether a squeeze for ``mod`` may be judged with the press after it: a volume-kept sub-goal whose
        pursuit and the trial's step budget both have room for the press."""
        return (mod.volume == "kept" and mod.function != "flatten" and action_number < int(cfg.subgoal_actions)
                and it + 1 < int(cfg.max_refine_steps))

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
        going_on = pursue(it, obs, clusters, unavailable)
        if going_on is not None:
            return going_on
        for _ in range(MAX_SUBGOAL_ASKS):
            with timings.stage("subgoals"):
                try:
                    sub = generate_subgoal(cfg.prompt, clusters, backend, SubgoalConfig(volume=cfg.subgoal_volume),
                                           clusters_llm=per.clusters_llm, unavailable=unavailable,
                                           log=_llm_logger(writer))
                except PromptDoesNotFit as e:  # the backend's context cannot hold the clay in any form
                    raise TrialFailed(str(e)) from None
            if not sub.ok:
                return Decision("failed", reason=sub.reply.get("reason"))
            if not sub.done and not sub.modifications and sub.dropped:  # every modification refused: ask again
                for d in sub.dropped:
                    writer.event("modification_refused", iteration=it, **d)
                    if isinstance(d.get("modification"), dict):
                        unavailable.append(d["modification"])
                continue
            if sub.done or not sub.modifications:
                why = sub.reply.get("answer_reason") or "no modification proposed"
                return own_press(it, obs, clusters, rejected, why)
            made = []  # (modification, action, info, goal, model goal) the robot can make, in the answer's order
            for mod in sub.modifications:
                goal = apply_modification(clusters, mod)
                model_goal = trained_form_goal(clusters, mod)
                action, info = action_for(mod, clusters, it, goal, model_goal, pairs=can_pair(mod, it, 1))
                if action is None:
                    unavailable.append(mod.to_dict())
                    rejected.append({"modification": mod.to_dict(), **info})
                    writer.event("action_rejected", iteration=it, modification=mod.to_dict(), **info)
                    continue
                made.append((mod, action, info, goal, model_goal))
                if cfg.subgoal_choice == "first" or not model_judges():
                    break
            if made:
                mod, action, info, goal, model_goal = (min(made, key=lambda m: predicted_after(m[2])) if len(made) > 1
                                                       else made[0])
                if len(made) > 1:
                    info = {**info, "chosen_among": [{"modification": m.to_dict(), "predicted_after_mm":
                                                      predicted_after(i)} for m, _, i, *_ in made]}
                return start_pursuit(it, obs, clusters, mod, action, info, goal, model_goal, sub.to_dict(), rejected)
        return own_press(it, obs, clusters, rejected, f"the robot cannot make any of the {len(rejected)} modifications "
                                                      f"proposed in {MAX_SUBGOAL_ASKS} requests")

    def start_pursuit(it, obs, clusters, mod, action, info, goal, model_goal, subgoal: dict, rejected) -> Decision:
        """Act on a new sub-goal (its first action) and begin its pursuit."""
        region_goal = mod.region(goal)
        before = float(chamfer(mod.region(clusters), region_goal))
        details = {"cluster": mod.to_dict()["cluster"], "modification": mod.to_dict(), "subgoal": subgoal,
                   "subgoal_pursuit": {"action": 1, "of": int(cfg.subgoal_actions), "asked_at": it},
                   "cd_to_subgoal_before": before, "rejected": rejected, **info}
        pursuit.clear()
        pursuit.update(mod=mod, goal_region=region_goal, made=1, first_before=before, before=before,
                       subgoal=subgoal, asked_at=it, obs=obs,
                       model_goal_region=None if model_goal is None else model_goal[mod.first],
                       **({"then": info["then"]} if "then" in info else {}))
        return Decision("act", action, details, goal_cluster=region_goal)

    def own_press(it, obs, clusters, rejected, why: str) -> Decision:
        """Where the reasoner says done or nothing it proposed can be made: the pipeline's own candidates, a
        flatten of each of the ``cfg.own_presses`` clusters standing highest, judged by the effect model; the
        first it predicts brings the clay closer is made, else refinement ends (``why``)."""
        from pipeline.geometry.modify import Modification
        from pipeline.subgoal.search import top_height

        if cfg.own_presses < 1 or not rec.world.can_press or not model_judges():
            return Decision("done", reason=why, details={"rejected": rejected})
        order = sorted(range(len(clusters)), key=lambda c: -top_height(clusters[c]))[: int(cfg.own_presses)]
        tried = []
        for c in order:
            mod = Modification(c, "flatten", (0.0, 0.0, -1.0), 1.0, volume=cfg.subgoal_volume)
            goal = apply_modification(clusters, mod)
            model_goal = trained_form_goal(clusters, mod)
            action, info = action_for(mod, clusters, it, goal, model_goal)
            if action is not None:
                subgoal = {"own": f"the pipeline's own press ({why}): the cluster standing highest of the "
                                  f"{len(order)} tried that the effect model predicts closer to the shape",
                           "modifications": [mod.to_dict()]}
                return start_pursuit(it, obs, clusters, mod, action, info, goal, model_goal, subgoal,
                                     rejected + tried)
            tried.append({"modification": mod.to_dict(), **info})
        return Decision("done", reason=f"{why}; and no press of the {len(order)} highest clusters is predicted to "
                                       "bring the clay closer", details={"rejected": rejected + tried})

    refine_stage(cfg, writer, rec, decide, on_step)
