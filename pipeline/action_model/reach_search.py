"""The best one action can do for a trial's sub-goals: how far a refinement action's target is from what
the robot can make in one step.

For each refinement step of a finished trial (a `refine` event with both sub-goal distances; see
pipeline.action_model.reach) the trial is replayed in a fresh world to the state before the step (the
simulator is deterministic for the trial's seed), and a grid of single actions is tried there on copies of
the state: grasps at the selected cluster's centroid along SEARCH_TURNS closing directions, closing to
D_FRACTIONS of the cluster's extent along that direction, at the cluster's centroid height and at the
lowest grasp; and, where the world can press, presses at the centroid with PRESS_TURNS pad rotations at
the sub-goal's top and PRESS_DEPTHS about it. Each result is captured and perceived as the trial's next
step was (the same camera-noise stream: the world draws it by the number of actions done; clustering
warm-started from the step before's clusters), and the selected cluster's region after is measured
against its sub-goal exactly as the pipeline measured it. The recorded action is executed the same way
first, and must reproduce the distance the trial logged (``recorded_matches``): the check that the replay
is the trial's.

Beside the grid, *sources* (``SearchConfig.models``, ``rules``, ``random``): what a policy would do from the
same state for the same sub-goal, measured the same way. A model checkpoint acts at the steps of its
primitive (a press model at presses, a grasp model at grasps); the rules are the pipeline's grasp and press
rules (pipeline.subgoal); Random is Table 1's (uniform over the action box, seeded by the trial's seed and
the step). So the packaged model, another checkpoint, the rules and Random meet on the reasoner's own
sub-goals from the pipeline's own states, without the effect model's choice among them.

Per step: the recorded action's distance after, the best candidate's (grasps and presses apart; the best
one's record as ``best_action``; None with the grid off: ``turns`` and ``press_turns`` 0), each source's, and the
share of candidates that brought the cluster closer; and the same against the step's modification at other
weights (``SearchConfig.weights``: the same candidates measured against smaller requests of the same kind). "No candidate closer" on most of a kind of sub-goal
says the sub-goals, not the model, are out of one action's reach.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from pipeline.common.config import json_form, with_defaults
from pipeline.common.errors import InputError
from pipeline.common.io import read_json, write_json

SEARCH_TURNS = 8  # closing directions: every 22.5 degrees
D_FRACTIONS = (0.4, 0.6, 0.8, 0.95)  # fingertip distance / the cluster's extent along the closing axis
PRESS_TURNS = 4  # pad rotations: every 45 degrees
PRESS_DEPTHS = (-0.002, 0.0, 0.002)  # m about the sub-goal's top (the press rule's: its z's TOP_QUANTILE)
MATCH_TOL_MM = 1e-3  # the recorded action's replayed distance must equal the logged one to this


@dataclass
class SearchConfig:
    """What ``sculpt train reach --search`` tries at each step."""

    turns: int = SEARCH_TURNS
    d_fractions: tuple[float, ...] = D_FRACTIONS
    press_turns: int = PRESS_TURNS
    press_depths: tuple[float, ...] = PRESS_DEPTHS
    kinds: tuple[str, ...] = ("grasp", "press")  # which refinement steps are searched (by the executed kind)
    # the same modification at these weights is measured too (the same candidates, other sub-goals): would
    # a smaller request of the same kind be within one action's reach?
    weights: tuple[float, ...] = (0.1, 0.25, 0.5)
    models: tuple[str, ...] = ()  # action checkpoints whose action is tried too (each at its primitive's steps)
    rules: bool = False  # the pipeline's grasp rule (grasp steps) and press rule (press steps) tried too
    random: int = 0  # this many uniform random actions of the step's kind (Table 1's Random) tried too



def grasp_candidates(cluster: np.ndarray, limits: dict, cfg: SearchConfig) -> list:
    """Grasps (pipeline.world.base.Grasp) at the centroid of ``cluster`` (P, 3) m: cfg.turns closing
    directions x cfg.d_fractions of its width along each (grasp_rule.cluster_width) x two heights (its
    centroid's, and the lowest grasp), kept inside ACTION_BOUNDS and the world's limits."""
    from pipeline.subgoal.grasp_rule import cluster_width
    from pipeline.world.base import ACTION_BOUNDS, ACTION_KEYS, Grasp, wrap_rz
    from pipeline.world.limits import clamp_grasp

    c = np.asarray(cluster, np.float64)
    centre = c.mean(0)
    z_low = float(limits.get("z_min") or 0.0)
    heights = sorted({max(float(centre[2]), z_low), z_low})
    out = []
    for k in range(int(cfg.turns)):
        rz = wrap_rz(math.pi * k / int(cfg.turns))
        width = cluster_width(c, np.array([math.cos(rz), math.sin(rz)]))
        for f in cfg.d_fractions:
            for z in heights:
                want = (float(centre[0]), float(centre[1]), z, rz, float(f) * width)
                g = Grasp(*(float(np.clip(v, *ACTION_BOUNDS[k])) for k, v in zip(ACTION_KEYS, want)))
                out.append(clamp_grasp(g, limits)[0])
    return out


def press_candidates(cluster: np.ndarray, goal: np.ndarray, cfg: SearchConfig) -> list:
    """Presses (pipeline.world.base.Press) at the centroid of ``cluster`` (P, 3) m: cfg.press_turns pad
    rotations x cfg.press_depths about the top of ``goal`` (its sub-goal cluster), inside PRESS_BOUNDS."""
    from pipeline.subgoal.press_rule import TOP_QUANTILE
    from pipeline.world.base import PRESS_BOUNDS, Press, wrap_rz

    centre = np.asarray(cluster, np.float64).mean(0)
    top = float(np.quantile(np.asarray(goal, np.float64)[:, 2], TOP_QUANTILE))
    x = float(np.clip(centre[0], *PRESS_BOUNDS["x"]))
    y = float(np.clip(centre[1], *PRESS_BOUNDS["y"]))
    return [Press(x, y, float(np.clip(top + dz, *PRESS_BOUNDS["z"])), wrap_rz(math.pi * k / int(cfg.press_turns)))
            for k in range(int(cfg.press_turns)) for dz in cfg.press_depths]


class Sources:
    """The policies ``SearchConfig`` names, loaded once: ``actions(...)`` gives each one's action for a step."""

    def __init__(self, cfg: SearchConfig):
        from .policy import GraspPredictor, PressPredictor, checkpoint_primitive

        self.cfg = cfg
        self.models = []  # (name, primitive, predictor)
        for path in cfg.models:
            primitive = checkpoint_primitive(path)
            make = PressPredictor if primitive == "press" else GraspPredictor
            self.models.append((f"model {path}", primitive, make.from_checkpoint(path)))

    def actions(self, kind: str, mod, clusters: np.ndarray, clay: np.ndarray, limits: dict,
                seed: int, step: int) -> list[tuple[str, object]]:
        """(name, Grasp or Press) of every source for one step of ``kind`` ('grasp' or 'press'): the sub-goal
        ``mod`` of ``clusters`` (K, P, 3) m, the perceived ``clay`` (M, 3) m, the world's ``limits``."""
        from pipeline.common.seeding import make_rng
        from pipeline.geometry.modify import apply_modification
        from pipeline.world.base import Grasp
        from pipeline.world.limits import clamp_grasp

        from .evaluate import press_from_normalized

        goal = apply_modification(clusters, mod)
        c = int(mod.cluster)
        out = []
        for name, primitive, predictor in self.models:
            if primitive != kind:
                continue
            if kind == "press":
                out.append((name, predictor.predict_press(clusters, goal, c)))
            else:
                out.append((name, clamp_grasp(predictor.predict_grasp(clusters, goal, c), limits)[0]))
        if self.cfg.rules:
            if kind == "press":
                from pipeline.subgoal.press_rule import press_for_flatten

                out.append(("press rule", press_for_flatten(clusters, goal, c, clay=clay)))
            else:
                from pipeline.subgoal.grasp_rule import grasp_for

                out.append(("grasp rule", clamp_grasp(grasp_for(mod, clusters[c], goal[c],
                                                                limits.get("z_min") or 0.0), limits)[0]))
        rng = make_rng(seed, "reach-search-random", step)
        for _ in range(int(self.cfg.random)):
            a = rng.uniform(-1.0, 1.0, size=5)
            out.append(("random", press_from_normalized(a)[0] if kind == "press"
                        else clamp_grasp(Grasp.from_normalized(a), limits)[0]))
        return out


def _distance_after(world, snap, record: dict, previous, goals: list[np.ndarray], cluster: int,
                    seed: int) -> list[float]:
    """Restore ``snap``, execute ``record``, perceive as the trial did, and return the CD (m) of the
    cluster's region after to each of ``goals``."""
    from pipeline.geometry.distances import chamfer
    from pipeline.perception import perceive
    from pipeline.runner.stages import cluster_now
    from pipeline.world.actions import execute

    world.restore(snap)
    execute(world, record)
    per = perceive(world.observe(), seed=seed, previous=previous)
    region = np.asarray(per.clusters)[cluster_now(per, cluster)]
    return [float(chamfer(region, g)) for g in goals]


def _searched_steps(trial: str | Path, cfg: SearchConfig):
    """(reader, {index: StepRecord}, {step: its refine event}, the steps to search, sorted) of ``trial``; a
    trial missing a step the replay needs is an error naming its steps folder."""
    from pipeline.trial import TrialReader

    from .reach import refine_events

    reader = TrialReader(trial)
    steps = {s.index: s for s in reader.steps()}
    events = refine_events(reader)
    missing = sorted(set(range(max(events) + 1)) - set(steps)) if events else []
    if missing:
        raise InputError(f"the refine events reach step {max(events)}, but the trial has no finished step "
                         f"{missing[0]} to replay", file=str(reader.root / "steps"), field="step", value=missing[0])
    return reader, steps, events, sorted(s for s in events if str(steps[s].action.get("kind")) in cfg.kinds
                                         and _single_cluster(steps[s].action))


def _single_cluster(action: dict) -> bool:
    """Whether a step's sub-goal modifies one cluster: the search's grid and measures are per cluster, so a
    layer's, a bar's or the whole shape's sub-goal (a list of clusters) is not searched."""
    cluster = (action.get("modification") or {}).get("cluster")
    return not isinstance(cluster, list) or len(cluster) == 1


def search_trial(trial: str | Path, cfg: SearchConfig, done: dict | None = None, on_step=None,
                 sources: Sources | None = None) -> list[dict]:
    """One record per searched refinement step of ``trial`` (module docstring). ``done``: {step: record}
    already measured (kept, not re-run); ``on_step(record)`` is called after each new one; ``sources``: the
    loaded policies of ``cfg`` (made here when not given)."""
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.modify import apply_modification
    from pipeline.perception.perceive import Perceived
    from pipeline.runner.stages import make_world
    from pipeline.runner.trial import config_of_trial
    from pipeline.world.actions import execute, record_of, recorded
    from pipeline.world.limits import world_limits

    from .reach import source_of, step_subgoal

    done = dict(done or {})
    reader, steps, events, wanted = _searched_steps(trial, cfg)
    tcfg = config_of_trial(trial)
    out = [done[s] for s in wanted if s in done]
    todo = [s for s in wanted if s not in done]
    if not todo:
        return sorted(out, key=lambda r: r["step"])
    world = make_world(tcfg)
    limits = world_limits(world)
    if sources is None:
        sources = Sources(cfg)
    for i in range(max(todo) + 1):
        if i in todo:
            action = steps[i].action
            mod, clusters, goal, before = step_subgoal(steps, i)
            weights = [w for w in cfg.weights if w != mod.weight]
            goals = [goal] + [apply_modification(clusters, replace(mod, weight=float(w)))[mod.cluster] for w in weights]
            previous = Perceived.from_npz_dict(before)
            snap = world.snapshot()
            measure = lambda rec: _distance_after(world, snap, rec, previous, goals, mod.cluster, tcfg.seed)  # noqa: E731
            rec_after = measure(recorded(action))
            tried = [record_of(g) for g in grasp_candidates(clusters[mod.cluster], limits, cfg)]
            n_grasps = len(tried)
            if world.can_press and cfg.press_turns > 0:
                tried += [record_of(p) for p in press_candidates(clusters[mod.cluster], goal, cfg)]
            measured = np.array([measure(t) for t in tried]).reshape(len(tried), len(goals))
            grasps, presses = measured[:n_grasps], measured[n_grasps:]
            kind = str(action.get("kind"))
            named = sources.actions(kind, mod, clusters, previous.clay, limits, tcfg.seed, i)
            by_source = [(name, record_of(a), measure(record_of(a))[0]) for name, a in named]
            world.restore(snap)
            b = float(events[i]["cd_to_subgoal_before"])
            cands = np.concatenate([grasps, presses])
            befores = [float(chamfer(clusters[mod.cluster], g)) for g in goals]
            mm = lambda v: float(v) * 1000 if v is not None else None  # noqa: E731
            least = lambda a, j=0: float(a[:, j].min()) if len(a) else None  # noqa: E731
            by_weight = [{"weight": float(w), "before_mm": bw * 1000, "recorded_after_mm": rec_after[j + 1] * 1000,
                          "best_after_mm": mm(least(cands, j + 1)), "best_grasp_after_mm": mm(least(grasps, j + 1)),
                          "candidates_closer_pct": 100.0 * float(np.mean(cands[:, j + 1] < bw)) if len(cands) else None}
                         for j, (w, bw) in enumerate(zip(weights, befores[1:]))]
            best = least(cands)
            rec_after = rec_after[0]
            r = {"trial": str(trial), "step": i, "kind": kind,
                 "source": source_of(action.get("chosen_by")), "function": mod.function, "weight": float(mod.weight),
                 "before_mm": b * 1000, "recorded_after_mm": rec_after * 1000,
                 "recorded_matches": abs(rec_after - float(events[i]["cd_to_subgoal_after"])) * 1000 <= MATCH_TOL_MM,
                 "best_after_mm": mm(best), "best_closer_pct": 100.0 * (1 - best / b) if best is not None else None,
                 "best_grasp_after_mm": mm(least(grasps)), "best_press_after_mm": mm(least(presses)),
                 "candidates_n": len(cands),
                 "candidates_closer_pct": 100.0 * float(np.mean(cands[:, 0] < b)) if len(cands) else None,
                 "best_action": tried[int(np.argmin(cands[:, 0]))] if len(cands) else None,
                 "before_recomputed_mm": befores[0] * 1000, "other_weights": by_weight,
                 "sources": [{"name": n, "action": a, "after_mm": d * 1000, "closer_pct": 100.0 * (1 - d / b)}
                             for n, a, d in by_source]}
            out.append(r)
            if on_step:
                on_step(r)
        execute(world, recorded(steps[i].action))
    return sorted(out, key=lambda r: r["step"])


def summarize_search(records: list[dict]) -> dict[str, dict]:
    """By sub-goal function (and "all"): {"n", "recorded_moved_pct", "any_moved_pct" (some candidate
    closer), "best_closer_median_pct", "candidates_closer_median_pct", "grasp_any_moved_pct",
    "press_any_moved_pct", "recorded_matches_pct", "other_weights" (the same against the modifications at
    SearchConfig.weights)}."""
    from .reach import grouped

    pct = lambda xs: 100.0 * float(np.mean(xs)) if len(xs) else None  # noqa: E731
    med = lambda xs: float(np.median(xs)) if len(xs) else None  # noqa: E731
    out = {}
    for name, rs in grouped(records, "function").items():
        searched = [r for r in rs if r.get("best_after_mm") is not None]  # the grid was on
        grasps = [r for r in searched if r["best_grasp_after_mm"] is not None]
        presses = [r for r in searched if r["best_press_after_mm"] is not None]
        out[name] = {"n": len(rs),
                     "recorded_moved_pct": pct([r["recorded_after_mm"] < r["before_mm"] for r in rs]),
                     "any_moved_pct": pct([r["best_after_mm"] < r["before_mm"] for r in searched]),
                     "best_closer_median_pct": med([r["best_closer_pct"] for r in searched]),
                     "candidates_closer_median_pct": med([r["candidates_closer_pct"] for r in searched]),
                     "grasp_any_moved_pct": pct([r["best_grasp_after_mm"] < r["before_mm"] for r in grasps]),
                     "press_any_moved_pct": pct([r["best_press_after_mm"] < r["before_mm"] for r in presses]),
                     "recorded_matches_pct": pct([r["recorded_matches"] for r in rs]),
                     "other_weights": _by_weight(searched)}
        if any(r.get("sources") for r in rs):
            out[name]["sources"] = summarize_sources(rs)
            out[name]["paired"] = paired_sources(rs)
    return out


def summarize_sources(records: list[dict]) -> dict[str, dict]:
    """Each source's actions over search records (their ``sources``), beside the trials' own: {name: {"n",
    "moved_pct", "closer_median_pct"}}, the trials' recorded actions as "recorded"."""
    rows: dict[str, list[float]] = {"recorded": [100.0 * (1 - r["recorded_after_mm"] / r["before_mm"])
                                                 for r in records]}
    for r in records:
        for src in r.get("sources", []):
            rows.setdefault(src["name"], []).append(float(src["closer_pct"]))
    return {name: {"n": len(v), "moved_pct": 100.0 * float(np.mean(np.array(v) > 0)),
                   "closer_median_pct": float(np.median(v))} for name, v in rows.items()}


def paired_sources(records: list[dict]) -> list[dict]:
    """Every two sources (but Random, which may act several times a step) over the steps both acted at:
    {"a", "b", "n", "median_diff_pp" (a's closer-% less b's, median over steps), "a_better_pct", "wilcoxon_p"
    (two-sided signed-rank test of the differences, zero differences dropped; None where all are zero)}."""
    from scipy.stats import wilcoxon

    names: list[str] = []
    for r in records:
        for src in r.get("sources", []):
            if src["name"] != "random" and src["name"] not in names:
                names.append(src["name"])
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            d = []
            for r in records:
                got = {x["name"]: float(x["closer_pct"]) for x in r.get("sources", [])}
                if a in got and b in got:
                    d.append(got[a] - got[b])
            d = np.asarray(d)
            if not len(d):
                continue
            p = float(wilcoxon(d).pvalue) if np.any(d != 0) else None
            out.append({"a": a, "b": b, "n": int(len(d)), "median_diff_pp": float(np.median(d)),
                        "a_better_pct": 100.0 * float(np.mean(d > 0)), "wilcoxon_p": p})
    return out


def _by_weight(records: list[dict]) -> dict[str, dict]:
    """The search figures against the same modifications at other weights: {weight: {"n", "recorded_moved_pct",
    "any_moved_pct", "grasp_any_moved_pct", "best_closer_median_pct"}}."""
    rows: dict[float, list[dict]] = {}
    for r in records:
        for w in r.get("other_weights", []):
            if w.get("best_after_mm") is None:
                continue
            rows.setdefault(float(w["weight"]), []).append(w)
    out = {}
    for w, ws in sorted(rows.items()):
        out[f"{w:g}"] = {"n": len(ws),
                         "recorded_moved_pct": 100.0 * float(np.mean([x["recorded_after_mm"] < x["before_mm"] for x in ws])),
                         "any_moved_pct": 100.0 * float(np.mean([x["best_after_mm"] < x["before_mm"] for x in ws])),
                         "grasp_any_moved_pct": 100.0 * float(np.mean([x["best_grasp_after_mm"] is not None
                                                                       and x["best_grasp_after_mm"] < x["before_mm"]
                                                                       for x in ws])),
                         "best_closer_median_pct": float(np.median([100 * (1 - x["best_after_mm"] / x["before_mm"])
                                                                    for x in ws]))}
    return out


def search_trials(trials: list[str | Path], out: str | Path, cfg: SearchConfig, progress: bool = True) -> dict:
    """Search every trial's steps, resumable: each step's record is written to ``out``/search/ as it is
    made and reused on a rerun with the same config (a different one is an error naming the file).
    Returns {"config", "records", "summary"} and writes it to ``out``/search.json."""
    out = Path(out)
    folder = out / "search"
    folder.mkdir(parents=True, exist_ok=True)
    cfg_path = folder / "config.json"
    want = json_form(asdict(cfg))
    if cfg_path.exists():
        have = read_json(cfg_path)
        # a folder from before a config field existed was made with that field's default
        if not isinstance(have, dict) or with_defaults(have, SearchConfig) != want:
            raise InputError("this folder holds a search made with another config; use a new --out",
                             file=str(cfg_path), value=have)
    else:
        write_json(cfg_path, want)
    from rich.progress import Progress

    records = []
    sources = Sources(cfg)
    total = sum(len(_searched_steps(t, cfg)[3]) for t in trials)
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("searching one action per sub-goal step", total=total)
        for t in trials:
            resolved = str(Path(t).resolve())
            name = Path(resolved).name + "-" + hashlib.sha1(resolved.encode()).hexdigest()[:8]
            path = folder / f"{name}.json"
            done = {int(r["step"]): r for r in read_json(path)} if path.exists() else {}
            bar.advance(task, len(done))

            def save(r, _path=path, _done=done):
                _done[r["step"]] = r
                write_json(_path, [_done[k] for k in sorted(_done)])
                bar.advance(task)

            records += search_trial(t, cfg, done, on_step=save, sources=sources)
    report = {"config": want, "records": records, "summary": summarize_search(records)}
    write_json(out / "search.json", report)
    return report
