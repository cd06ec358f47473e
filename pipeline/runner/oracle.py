"""The oracle sculptor: the paper's human oracle, given the explicit 3D goal.

It follows the same coarse-to-fine process as the pipeline, with an explicit goal (the shape
prior's template for the prompt): it places one ball per occupied cell of the goal, bottom-up, then
refines with grasps chosen by search in the clay world: at each step it tries candidate grasps on
copies of the world state (snapshot / restore) and executes the one that most lowers the Chamfer
distance of the clay to the goal, stopping when no candidate lowers it by ``oracle_min_gain``.
Candidates compare the clay's width with the goal's along each closing direction (a sculptor thins
what is too thick and flattens round flanks against flat faces). The search sees the simulator's
particles (what a human sculptor knows of the real clay); the recorded steps go through the same
cameras and perception as the pipeline's.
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
SHAPING_TURNS = 8  # closing directions tried at each centre: every 22.5 degrees
FLATTEN = (0.9, 0.8)  # where the goal is as wide as the clay: fingertip distance / clay width
MIN_BAND, MIN_GAP = 0.0025, 0.003  # metres: run_width's least band about the axis and largest gap
GOAL_MARGIN = 0.97  # the goal is "narrower" where its width is under this share of the clay's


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
    to GOAL_POINTS with a fixed seed so that candidates are compared on equal terms. The clay is the
    simulator's particles, the whole body of it, as a sculptor knows the clay in their hands; no
    sensor noise decides between candidates."""
    from pipeline.geometry.distances import chamfer

    rng = make_rng(seed, "oracle-distance")
    return float(chamfer(_subsample(particles, GOAL_POINTS, rng), _subsample(goal, GOAL_POINTS, rng)))


def point_spacing(points: np.ndarray) -> float:
    """Median nearest-neighbour distance of a cloud (M, 3), metres: its sampling step."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    if len(pts) < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.median(d[:, 1]))


def run_width(points: np.ndarray, point: np.ndarray, rz: float, spacing: float) -> float:
    """Width (m) of the solid ``points`` (M, 3) along the closing axis (cos rz, sin rz, 0) through ``point``:
    the contiguous run of points near the axis that holds the point (gaps under 1.6 sampling steps,
    and at least MIN_GAP), plus one step for the samples' own extent; 0 when no point lies near ``point``.

    Unlike grasp_data.local_width, other parts of the shape further along the axis do not count: the
    far bar of an X is not between the fingertips."""
    u = np.array([math.cos(rz), math.sin(rz), 0.0])
    v = np.array([-u[1], u[0], 0.0])
    rel = np.asarray(points, np.float64) - point
    # a band wide enough to hold points of an irregular sample (clay particles), gaps a sample can have
    band, gap = max(0.75 * math.sqrt(2.0) * spacing, MIN_BAND), max(1.6 * spacing, MIN_GAP)
    t = np.sort(rel[(np.abs(rel @ v) < band) & (np.abs(rel[:, 2]) < band)] @ u)
    if len(t) == 0:
        return 0.0
    i = int(np.argmin(np.abs(t)))
    if abs(t[i]) > gap:
        return 0.0
    lo = hi = i
    while lo > 0 and t[lo] - t[lo - 1] < gap:
        lo -= 1
    while hi < len(t) - 1 and t[hi + 1] - t[hi] < gap:
        hi += 1
    return float(t[hi] - t[lo]) + spacing


def candidate_centres(particles: np.ndarray, goal: np.ndarray, cells=None, max_excess: int = 4) -> list[np.ndarray]:
    """Where to try a grasp: the goal's cell centres that hold clay (the balls the oracle placed) and the
    well-separated clay points lying furthest outside the goal."""
    from scipy.spatial import cKDTree

    from pipeline.world.base import CELL_SIZE, cell_center

    pts = np.asarray(particles, np.float64)
    tree = cKDTree(pts)
    out: list[np.ndarray] = []
    for cell in cells or []:
        c = np.asarray(cell_center(cell), np.float64)
        if tree.query_ball_point(c, 0.5 * CELL_SIZE, return_length=True) > 0:
            out.append(c)
    excess, _ = cKDTree(goal).query(pts)
    added = 0
    for i in np.argsort(-excess):
        if excess[i] <= 1e-4 or added >= max_excess:
            break
        if all(np.linalg.norm(pts[i, :2] - c[:2]) > 0.008 for c in out):
            out.append(pts[i])
            added += 1
    return out


def candidate_grasps(particles: np.ndarray, goal: np.ndarray, n: int, limits: dict,
                     rng: np.random.Generator, cells=None) -> list[Grasp]:
    """Up to ``n`` grasps that shape the clay toward the goal, most promising first.

    particles: (P, 3) clay, goal: (G, 3) solid goal cloud, metres; cells: the goal's occupied cells.
    At each centre (``candidate_centres``) and each of SHAPING_TURNS closing directions, the clay's and
    the goal's widths along the closing axis are compared (``run_width``): where the goal is narrower
    the fingertips close to the goal's width (the clay is squeezed to it, and flows along the other
    axes, into the gaps between balls); where it is as wide, a gentle squeeze (FLATTEN) flattens the
    ball's round flank against the goal's flat face. Candidates are ranked by the share of the clay's
    width that the goal lacks; at each centre the goal's thinnest direction comes first (a sculptor
    thins a bar across it, not along a diagonal), other directions at half weight and less, with a
    little noise to break ties.
    """
    pts = np.asarray(particles, np.float64)
    goal = np.asarray(goal, np.float64)
    sp_clay, sp_goal = point_spacing(pts), point_spacing(goal)
    lo = {k: b[0] for k, b in ACTION_BOUNDS.items()}
    hi = {k: b[1] for k, b in ACTION_BOUNDS.items()}
    z_min = limits.get("z_min") or lo["z"]
    d_max = min(hi["d"], 0.999 * (limits.get("d_max") or hi["d"]))
    scored: list[tuple[float, Grasp]] = []
    for c in candidate_centres(pts, goal, cells):
        x, y = float(np.clip(c[0], lo["x"], hi["x"])), float(np.clip(c[1], lo["y"], hi["y"]))
        z = float(np.clip(c[2], z_min + 1e-4, hi["z"]))
        c = np.array([x, y, z])  # the widths where the fingertips will close
        turns = [wrap_rz(-math.pi / 2 + k * math.pi / SHAPING_TURNS) for k in range(SHAPING_TURNS)]
        widths = [(rz, run_width(pts, c, rz, sp_clay), run_width(goal, c, rz, sp_goal)) for rz in turns]
        thinnest = min((gw for _, _, gw in widths if gw > 0.0), default=0.0)
        for rz, cw, gw in widths:
            if cw <= lo["d"] or gw == 0.0:  # no clay to grasp, or no goal here (a squeeze cannot put it back)
                continue
            if gw < GOAL_MARGIN * cw:  # squeeze to the goal's width, across its thinnest direction first
                primary = gw <= 1.02 * thinnest
                options = [((1.0 - gw / cw) * (1.0 if primary else 0.5 * thinnest / gw), gw)]
            else:
                options = [(0.05 * (1.0 - f), f * cw) for f in FLATTEN]
            for score, d in options:
                d = float(np.clip(d, lo["d"], d_max))
                if d >= cw:
                    continue
                scored.append((score + rng.uniform(0.0, 1e-3), Grasp(x, y, z, rz, d)))
    scored.sort(key=lambda sg: -sg[0])
    return [g for _, g in scored[:n]]


def sculpt_oracle(cfg: TrialConfig, writer: TrialWriter, timings: Timings, on_step=None) -> None:
    """Place the goal's cells, then refine by grasp search toward the goal (see the module docstring)."""
    from pipeline.world.limits import world_limits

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
            for g in candidate_grasps(world.particles(), goal, cfg.oracle_candidates, limits, rng, cells=cells):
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
