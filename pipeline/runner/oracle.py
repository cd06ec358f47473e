"""The oracle sculptor: the paper's human oracle, given the explicit 3D goal.

It follows the same coarse-to-fine process as the pipeline, with an explicit goal (the shape
prior's template for the prompt): it places one ball per occupied cell of the goal, bottom-up, then
refines with grasps chosen by search in the clay world: at each step it tries candidate grasps on
copies of the world state (snapshot / restore) and executes the one that most lowers the Chamfer
distance of the clay to the goal, stopping when no candidate lowers it by ``oracle_min_gain``.
The search sees the simulator's particles (what a human sculptor sees of the real clay); the
recorded steps go through the same cameras and perception as the pipeline's.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.common.io import read_json
from pipeline.common.seeding import make_rng
from pipeline.trial import TrialWriter, layout
from pipeline.world.base import ACTION_BOUNDS, Grasp, wrap_rz

from .config import TrialConfig
from .steps import Timings

GOAL_POINTS = 1024  # points of the goal and of the clay compared by the search
# (turn of the closing axis from across the local major axis, fingertip distance / local width) per region
SQUEEZES = ((math.pi / 2, 0.85), (math.pi / 2, 0.7), (0.0, 0.85), (math.pi / 4, 0.8))


def goal_cloud(cfg: TrialConfig):
    """The explicit goal for the prompt: the shape prior's result (cloud (N, 3) metres and occupancy)."""
    from pipeline.prior import shape_prior

    return shape_prior(cfg.prompt, name=cfg.prior, seed=cfg.seed)


def _subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    points = np.asarray(points, np.float64)
    if len(points) <= n:
        return points
    return points[rng.choice(len(points), n, replace=False)]


def goal_distance(particles: np.ndarray, goal: np.ndarray, seed: int = 0) -> float:
    """Chamfer distance (pipeline.geometry.distances.chamfer) of the clay to the goal, both subsampled
    to GOAL_POINTS with a fixed seed so that candidates are compared on equal terms."""
    from pipeline.geometry.distances import chamfer

    rng = make_rng(seed, "oracle-distance")
    return float(chamfer(_subsample(particles, GOAL_POINTS, rng), _subsample(goal, GOAL_POINTS, rng)))


def candidate_grasps(particles: np.ndarray, goal: np.ndarray, n: int, limits: dict,
                     rng: np.random.Generator) -> list[Grasp]:
    """Grasps aimed where the clay lies furthest outside the goal, squeezing it back in.

    particles: (P, 3) clay, goal: (G, 3), metres. For each of the worst regions the closing axis is
    the direction from the region toward the nearest goal points' horizontal spread (and a few
    rotations of it); the fingertip distance is a fraction of the clay's local width there.
    """
    from scipy.spatial import cKDTree

    from pipeline.action_model.grasp_data import local_width

    pts = np.asarray(particles, np.float64)
    excess, _ = cKDTree(goal).query(pts)
    order = np.argsort(-excess)
    centres: list[np.ndarray] = []
    for i in order:  # well-separated worst points
        if excess[i] <= 1e-4 or len(centres) >= max(1, math.ceil(n / len(SQUEEZES))):
            break
        if all(np.linalg.norm(pts[i, :2] - c[:2]) > 0.008 for c in centres):
            centres.append(pts[i])
    if not centres:
        return []
    out = []
    lo = {k: b[0] for k, b in ACTION_BOUNDS.items()}
    hi = {k: b[1] for k, b in ACTION_BOUNDS.items()}
    z_min = limits.get("z_min") or lo["z"]
    d_max = limits.get("d_max") or hi["d"]
    for c in centres:
        near = pts[np.linalg.norm(pts[:, :2] - c[:2], axis=1) < 0.01]
        cov = np.cov((near[:, :2] - near[:, :2].mean(0)).T) if len(near) > 3 else np.eye(2)
        w, v = np.linalg.eigh(cov)
        major = math.atan2(v[1, 1], v[0, 1])
        # mostly gentle squeezes across the local major axis: the coarse shape is near its goal, and a
        # deep squeeze moves more clay out of the goal than back in
        for turn, fraction in SQUEEZES:
            rz = wrap_rz(major + turn + rng.normal(0, 0.05))
            z = float(np.clip(near[:, 2].mean() if len(near) else c[2], z_min + 1e-4, hi["z"]))
            x, y = float(np.clip(c[0], lo["x"], hi["x"])), float(np.clip(c[1], lo["y"], hi["y"]))
            width = local_width(pts, np.array([x, y, z]), rz)  # where the plates will close
            d = float(np.clip(fraction * width, lo["d"], min(hi["d"], 0.999 * d_max)))
            g = Grasp(x, y, z, rz, d)
            out.append(g)
            if len(out) >= n:
                return out
    return out


def sculpt_oracle(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    """Place the goal's cells, then refine by grasp search toward the goal (see the module docstring)."""
    from pipeline.action_model.grasp_data import world_limits

    from .trial import Decision, coarse_stage, refine_stage

    prior = goal_cloud(cfg)
    goal = np.asarray(prior.cloud, np.float64)
    if not (writer.root / layout.PLAN_JSON).exists():
        writer.write_plan({"prompt": cfg.prompt, "cells": prior.cells(),
                           "iterations": [{"role": "oracle", "note": "explicit goal: the prior's occupancy"}],
                           "prior": prior.describe()})
    cells = read_json(writer.root / layout.PLAN_JSON)["cells"]
    rec = coarse_stage(cfg, writer, timings, cells, on_step)
    limits = world_limits(rec.world)

    def decide(it: int, obs) -> Decision:
        world = rec.world
        with timings.stage("oracle_search"):
            current = goal_distance(world.particles(), goal, cfg.seed)
            rng = make_rng(cfg.seed, "oracle-candidates", it)
            snap = world.snapshot()
            best, best_d = None, current
            for g in candidate_grasps(world.particles(), goal, cfg.oracle_candidates, limits, rng):
                try:
                    world.grasp(g)
                except Exception:  # refused or diverged on this candidate: skip it
                    world.restore(snap)
                    continue
                dist = goal_distance(world.particles(), goal, cfg.seed)
                world.restore(snap)
                if dist < best_d:
                    best, best_d = g, dist
        if best is None or (current - best_d) < cfg.oracle_min_gain * current:
            return Decision("done", reason=f"no candidate lowers the goal distance {current:.6f} by "
                                           f"{cfg.oracle_min_gain:.0%}")
        return Decision("grasp", best, {"goal_distance_before": current, "goal_distance_expected": best_d})

    refine_stage(cfg, writer, rec, decide, on_step)
