"""Evaluation of action policies: MSE on normalised actions (Table 1's real-world-goal columns) and the
synthetic-goal experiment (its synthetic-goal columns).

Synthetic goals: for each unseen shape (the prior's ring = circle, triangle, column, star, cube) and
initialisation, the clay is built in a fresh world and perceived; a random modification of one cluster
(the modification API) makes the sub-goal (``subgoal="modification"``, the paper's), or a hidden grasp,
drawn as the collection draws them and executed from the same state, does (``subgoal="grasp"``: a
sub-goal some grasp is known to reach, so the experiment asks whether a policy recovers that grasp
from what it did to the clay; the hidden grasp scores "moved" nearly always). Every policy then starts from the same snapshot, predicts a
grasp for (selected cluster, sub-goal cluster), the grasp is executed, and the result is perceived.
Reported per run: CD, EMD, HD (metres) between the sub-goal's complete cloud and the result's, and
whether the selected region moved toward its sub-goal: the region is the part of the perceived clay
nearest the selected cluster's centroid among the case's centroids, and it moved when its CD to the
sub-goal cluster fell. Before and after are captured with the same camera-noise draw and cut by the
same rule, so a grasp that leaves the region alone measures exactly as before (not moved), and only
what the grasp changed moves the figure. (Comparing the re-clustered cluster of a new noisy capture
with the original one instead charges every grasp the change of k-means membership and of sensor
noise between two perceptions, which exceeds what one grasp changes.)
A predicted grasp is clamped to what the world can execute (z at or above the plates' table
clearance, d below the open width), as a robot's safety limits would; clamps are counted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pipeline.common.seeding import make_rng
from pipeline.world.base import DEFAULT_PRESET, PRESS_BOUNDS, PRESS_KEYS, Grasp, Press, wrap_rz
from pipeline.world.limits import clamp_grasp, world_limits

from .grasp_data import GOAL_SHAPES, build_shape, make_world, match_cluster, perceive_clusters, template_occupancy
from .representation import StackPairs, frame_anchors, from_frame, make_inputs


def mse(pred: np.ndarray, target: np.ndarray) -> float:
    """Mean squared error over all samples and the 5 dimensions: (B, 5) x 2 -> float."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    if pred.shape != target.shape:
        raise ValueError(f"prediction {pred.shape} and target {target.shape} differ")
    return float(((pred - target) ** 2).mean()) if pred.size else float("nan")


def mse_per_dim(pred: np.ndarray, target: np.ndarray) -> list[float]:
    """Mean squared error of each of the 5 action dimensions (x, y, z, rz, d): (B, 5) x 2 -> 5 floats."""
    pred, target = np.asarray(pred, np.float64), np.asarray(target, np.float64)
    if pred.shape != target.shape:
        raise ValueError(f"prediction {pred.shape} and target {target.shape} differ")
    return [float(v) for v in ((pred - target) ** 2).mean(0)] if len(pred) else [float("nan")] * 5


@dataclass
class GoalConfig:
    """The synthetic-goal experiment."""

    preset: str = DEFAULT_PRESET  # clay world preset
    shapes: tuple[str, ...] = GOAL_SHAPES  # unseen shapes (prior template names)
    inits: int = 2  # initialisations per shape (world seeds)
    runs: int = 10  # runs per model: the shape x init cases, cycled
    weight: tuple[float, float] = (0.3, 0.8)  # modification weight range of the sub-goals
    subgoal: str = "modification"  # modification (the paper's) | grasp (the result of a hidden grasp)
    distance_points: int = 1024  # both complete clouds are FPS-downsampled to this for CD/EMD/HD
    seed: int = 0


@dataclass
class GoalCase:
    """One starting state and its sub-goal: clusters, subgoal (K, P, 3) metres, selected cluster."""

    shape: str
    init: int
    world_seed: int
    clusters: np.ndarray
    subgoal: np.ndarray
    selected: int
    modification: dict
    snapshot: dict | None = None
    perceived: object = None


def _sample_subgoal(clusters: np.ndarray, rng: np.random.Generator, weight: tuple[float, float]):
    from pipeline.geometry.modify import apply_modification
    from pipeline.geometry.pairs import random_modification

    mod = random_modification(rng, int(rng.integers(len(clusters))), weight_range=tuple(weight))
    return apply_modification(clusters, mod), mod


SUBGOAL_KINDS = ("modification", "grasp")


def _grasp_subgoal(world, per, rng: np.random.Generator, collect=None):
    """Execute a grasp drawn as the collection draws its large grasps (grasp_data.execute_sampled_grasp with
    ``collect``, the dataset's CollectConfig; None: the defaults), perceive the result, and return
    (sub-goal stack (K, P, 3) indexed like ``per``'s clusters, selected cluster, the grasp's record); the
    world is left after the grasp (the caller restores its snapshot)."""
    from .grasp_data import CollectConfig, execute_sampled_grasp

    clusters = np.asarray(per.clusters, np.float32)
    cfg = collect if collect is not None else CollectConfig()
    grasp, sel, _ = execute_sampled_grasp(world, clusters, np.asarray(per.clay), cfg, rng, world_limits(world))
    if grasp is None:
        raise RuntimeError(f"no executable hidden grasp in {cfg.max_tries} draws")
    after = perceive_clusters(world, seed=int(rng.integers(2 ** 31)), previous=per)
    res = np.asarray(after.clusters, np.float32)
    if after.from_previous is not None:
        order = np.asarray(after.from_previous, np.int64)
    else:  # clustered afresh: each previous region is the nearest new centroid
        order = np.array([match_cluster(res.mean(1), c) for c in clusters.mean(1)], np.int64)
    return res[order], int(sel), {"function": "grasp", "grasp": grasp.to_dict()}


def make_goal_cases(cfg: GoalConfig, world_factory: Callable = make_world,
                    collect=None) -> tuple[list[GoalCase], object]:
    """Build the cases (each with a world snapshot) and return them with the one world they restore into.
    ``collect``: the dataset's CollectConfig, which the hidden grasps of ``subgoal="grasp"`` are drawn by
    (the width their d is a fraction of, the fractions); None: the collection defaults."""
    from pipeline.common.errors import InputError

    if cfg.subgoal not in SUBGOAL_KINDS:
        raise InputError(f"unknown sub-goal kind '{cfg.subgoal}'. Available: {', '.join(SUBGOAL_KINDS)}",
                         field="goals.subgoal", value=cfg.subgoal)
    cases, world = [], None
    combos = [(s, i) for s in cfg.shapes for i in range(cfg.inits)]
    for r in range(cfg.runs):
        shape, init = combos[r % len(combos)]
        rng = make_rng(cfg.seed, "goal", shape, init, r)
        wseed = int(make_rng(cfg.seed, "goal-world", shape, init).integers(2 ** 31))
        world = world_factory(cfg.preset, seed=wseed)
        build_shape(world, template_occupancy(shape))
        per = perceive_clusters(world, seed=int(rng.integers(2 ** 31)))
        clusters = np.asarray(per.clusters, np.float32)
        snap = world.snapshot()
        if cfg.subgoal == "grasp":
            subgoal, selected, record = _grasp_subgoal(world, per, rng, collect)
            world.restore(snap)
        else:
            subgoal, mod = _sample_subgoal(clusters, rng, cfg.weight)
            selected, record = int(mod.cluster), mod.to_dict()
        cases.append(GoalCase(shape, init, wseed, clusters, np.asarray(subgoal, np.float32), selected, record,
                              snap, per))
    return cases, world


def _distances(a: np.ndarray, b: np.ndarray, n: int) -> dict:
    from pipeline.geometry.distances import chamfer, emd, hausdorff
    from pipeline.geometry.sampling import farthest_point_sampling

    a = a[farthest_point_sampling(a, min(n, len(a)), start=0)]
    b = b[farthest_point_sampling(b, min(n, len(b)), start=0)]
    return {"cd": chamfer(a, b), "emd": emd(a, b), "hd": hausdorff(a, b)}


def _measured_clay(particles: np.ndarray, seed: int) -> np.ndarray:
    """The perceived clay points (M, 3) of a capture of ``particles`` with the noise draw of ``seed``
    (perception's clay isolation only: the measure needs no clusters)."""
    from pipeline.perception import PerceptionConfig, isolate_clay
    from pipeline.world.observe import capture

    return isolate_clay(capture(particles, make_rng(seed, "goal-measure")), PerceptionConfig())[0]


def region_points(clay: np.ndarray, centroids: np.ndarray, k: int) -> np.ndarray:
    """The points of ``clay`` (M, 3) whose nearest of ``centroids`` (K, 3) is number ``k`` (the whole clay
    if none is, which only happens when the clay has left the region entirely)."""
    from scipy.spatial import cKDTree

    clay = np.asarray(clay, np.float64)
    _, near = cKDTree(np.asarray(centroids, np.float64)).query(clay, k=1)
    pts = clay[near == k]
    return pts if len(pts) else clay


def press_from_normalized(pred: np.ndarray) -> tuple[Press, bool]:
    """A press model's (5,) normalised output (the 5D layout, ACTION_BOUNDS) -> the Press it asks for,
    with z raised to the press's lowest height and everything kept in PRESS_BOUNDS; and whether that
    changed it."""
    a = Grasp.from_normalized(pred)
    want = np.array([a.x, a.y, a.z, a.rz])
    lo = np.array([PRESS_BOUNDS[k][0] for k in PRESS_KEYS])
    hi = np.array([PRESS_BOUNDS[k][1] for k in PRESS_KEYS])
    got = np.clip(want, lo, hi)
    got[3] = wrap_rz(float(got[3]))
    return Press(*(float(v) for v in got)), bool(np.any(np.abs(got - want) > 1e-12))


def uses_press(case: GoalCase) -> bool:
    """Whether a case's sub-goal is one a press makes (its modification is a flatten)."""
    return (case.modification or {}).get("function") == "flatten"


def run_policy_on_case(policy, representation: str, n_points: int, case: GoalCase, world, cfg: GoalConfig,
                       seed: int, press_policy=None) -> dict:
    """Restore the case's world, predict and execute one action, and measure the result: a grasp, or a
    press from ``press_policy`` where the sub-goal is a flatten and the world can press."""

    def choose(world):
        pairs = StackPairs(case.clusters[None], case.subgoal[None], [case.selected])
        state, goal = make_inputs(representation, pairs, n_points)
        pressing = press_policy is not None and uses_press(case) and getattr(world, "can_press", False)
        pred = from_frame((press_policy if pressing else policy).predict(state, goal),
                          frame_anchors(representation, pairs))[0]
        if pressing:
            return press_from_normalized(pred)
        return clamp_grasp(Grasp.from_normalized(pred), world_limits(world))

    return _run_action_on_case(case, world, cfg, seed, choose)


def run_rule_on_case(case: GoalCase, world, cfg: GoalConfig, seed: int) -> dict:
    """The pipeline's geometric rules on a case (a reference row): given the case's modification, the press
    rule where it is a flatten and the world can press (``pipeline.subgoal.press_rule``), else the grasp rule
    (``pipeline.subgoal.grasp_rule``); executed and measured as a policy's action is."""
    from pipeline.geometry.modify import MODIFICATIONS, Modification
    from pipeline.subgoal.grasp_rule import grasp_for
    from pipeline.subgoal.press_rule import press_for_flatten

    if (case.modification or {}).get("function") not in MODIFICATIONS:
        raise ValueError(f"the rules need a modification sub-goal, not {case.modification!r}")
    mod = Modification.from_record(case.modification)

    def choose(world):
        if uses_press(case) and getattr(world, "can_press", False):
            clay = getattr(case.perceived, "clay", None)
            return press_for_flatten(case.clusters, case.subgoal, case.selected, clay=clay), False
        limits = world_limits(world)
        grasp = grasp_for(mod, case.clusters[case.selected], case.subgoal[case.selected], limits.get("z_min") or 0.0)
        return clamp_grasp(grasp, limits)

    return _run_action_on_case(case, world, cfg, seed, choose)


def _run_action_on_case(case: GoalCase, world, cfg: GoalConfig, seed: int, choose: Callable) -> dict:
    """Restore the case's world, execute the action ``choose(world) -> (Grasp | Press, clamped)`` returns,
    and measure the result against the case's sub-goal (module docstring)."""
    from pipeline.geometry.distances import chamfer

    world.restore(case.snapshot)
    before_particles = np.array(world.particles(), copy=True)
    action, clamped = choose(world)
    pressing = isinstance(action, Press)
    if pressing:
        world.press(action)
    else:
        world.grasp(action)
    after = perceive_clusters(world, seed=seed, previous=case.perceived)
    res = np.asarray(after.clusters, np.float32)
    m = match_cluster(res.mean(1), case.clusters[case.selected].mean(0))
    target = case.subgoal[case.selected]
    centroids = case.clusters.mean(1)
    region_before = chamfer(region_points(_measured_clay(before_particles, seed), centroids, case.selected), target)
    region_after = chamfer(region_points(_measured_clay(world.particles(), seed), centroids, case.selected), target)
    out = _distances(case.subgoal.reshape(-1, 3), res.reshape(-1, 3), cfg.distance_points)
    out.update(shape=case.shape, init=case.init, primitive="press" if pressing else "grasp",
               **{"press" if pressing else "grasp": action.to_dict()}, clamped=bool(clamped),
               contact=bool((getattr(world, "last_action", None) or {}).get("contact", True)),
               region_cd_before=region_before, region_cd_after=region_after,
               cluster_cd_before=chamfer(case.clusters[case.selected], target), cluster_cd_after=chamfer(res[m], target),
               moved=bool(region_after < region_before))
    return out
