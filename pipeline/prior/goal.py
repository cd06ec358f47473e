"""The smooth goal: the prior's shape as a solid with the volume of the planned clay (a trial's goal.ply).

The placement grid holds 1.5 cm balls in 1.5 cm cells, so the balls fill about half of what the
prior's shape occupies; and their occupancy is what the placement already equals. What refinement aims
at is the shape itself, made of the clay the robot has: the prior's solid (a template's mask, or a
solid filled from the prior's cloud) scaled about the centre of its footprint, horizontally by s_h
and vertically by s_z, so that its volume equals the planned balls' (s_h^2 * s_z = V_balls / V_shape).
Of that one-parameter family (s_h between 1 and sqrt(V_balls / V_shape): from "only lower" to "only
narrower") the member nearest the planned balls (Chamfer distance to ideal balls at the planned
cells) is the goal: the closest smooth shape the clay can be moved into. The goal is sampled as a
solid cloud (uniform in its volume, seeded) and as its visible surface (the outer shell without the
face on the table), which is what cameras can compare with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng
from pipeline.world.base import BALL_DIAMETER, CELL_SIZE, GRID_CELLS, cell_center

from .base import PriorResult, metres_to_grid

GOAL_POINTS = 4096  # points of goal.ply (uniform in the solid)
SURFACE_POINTS = 2048  # points of the visible surface
FIT_STEPS = 9  # members of the scale family compared with the planned balls
FIT_POINTS = 1024  # points per cloud in that comparison
VOLUME_STEP = 0.001  # m, lattice step of the volume and bounding-box estimate (75 per grid side)
SHELL = 0.0015  # m, a solid point is on the surface when a step this long leaves the solid
WORKSPACE = GRID_CELLS * CELL_SIZE  # m, the grid's side: the goal stays inside it
BALL_VOLUME = 4.0 / 3.0 * math.pi * (BALL_DIAMETER / 2) ** 3  # m^3

Solid = Callable[[np.ndarray], np.ndarray]  # (M, 3) metres -> (M,) bool: inside the shape


@dataclass
class SmoothGoal:
    """cloud: (N, 3) float32 metres, uniform in the solid; surface: (S, 3) float32 metres, its visible shell
    (top and sides); made: how it was made (recorded in trial.json as ``goal_made``)."""

    cloud: np.ndarray
    surface: np.ndarray
    made: dict = field(default_factory=dict)


def _lattice(step: float = VOLUME_STEP) -> np.ndarray:
    """(M, 3) metres: the centres of a cubic lattice over the grid's volume."""
    n = int(round(WORKSPACE / step))
    ax = (np.arange(n) + 0.5) * step
    X, Y, Z = np.meshgrid(ax - WORKSPACE / 2, ax - WORKSPACE / 2, ax, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


class _Points:
    """A template lattice made of given grid-coordinate points (the templates read only X, Y, Z)."""

    def __init__(self, g: np.ndarray):
        self.X, self.Y, self.Z = g[:, 0], g[:, 1], g[:, 2]


def template_solid(build: Callable, params: dict) -> Solid:
    """The solid of a template (``pipeline.prior.shapes.Template.build`` with ``params``) in metres."""
    return lambda pts: np.asarray(build(_Points(metres_to_grid(pts)), params), dtype=bool)


def solid_from_cloud(cloud: np.ndarray, voxel: float = 0.0025) -> Solid:
    """A solid from a (surface) cloud (N, 3) metres: its voxels at ``voxel`` m, closed by one voxel and
    with enclosed cavities filled (a Point-E cloud is a surface; a solid cloud stays itself)."""
    from scipy import ndimage

    pts = np.asarray(cloud, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0 or not np.isfinite(pts).all():
        raise InputError("a shape cloud must be a finite, non-empty (N, 3) array", field="cloud",
                         value=getattr(pts, "shape", None))
    lo = pts.min(0) - 2 * voxel
    idx = np.floor((pts - lo) / voxel).astype(int)
    shape = idx.max(0) + 3
    occ = np.zeros(shape, dtype=bool)
    occ[tuple(idx.T)] = True
    occ = ndimage.binary_closing(occ, iterations=1)
    occ = ndimage.binary_fill_holes(occ)

    def inside(p: np.ndarray) -> np.ndarray:
        i = np.floor((np.asarray(p, dtype=np.float64) - lo) / voxel).astype(int)
        ok = np.all((i >= 0) & (i < shape), axis=1)
        out = np.zeros(len(i), dtype=bool)
        out[ok] = occ[tuple(i[ok].T)]
        return out

    return inside


def prior_solid(prior: PriorResult) -> tuple[Solid, str]:
    """The prior's shape as a solid, and how it was had: the template's own mask where the prior is a
    template, else a solid filled from its cloud."""
    if prior.solid is not None:
        return prior.solid, "template mask"
    return solid_from_cloud(prior.cloud), "filled from the prior's cloud"


def ideal_balls(cells, rng: np.random.Generator, per_ball: int = 64) -> np.ndarray:
    """(len(cells) * per_ball, 3) points uniform in 1.5 cm balls at the centres of ``cells``."""
    from pipeline.world.balls import sample_ball

    if not len(cells):
        raise InputError("the plan has no cells, so there is no clay to shape", field="cells")
    return np.concatenate([sample_ball(rng, per_ball) + cell_center(c) for c in cells]).astype(np.float64)


class _Scaled:
    """A solid scaled about (cx, cy, 0) by (s_h, s_h, s_z), sampled by rejection in its bounding box."""

    def __init__(self, solid: Solid, centre, lo: np.ndarray, hi: np.ndarray, s_h: float, s_z: float):
        self.solid, self.s = solid, np.array([s_h, s_h, s_z])
        self.c = np.array([centre[0], centre[1], 0.0])
        self.lo, self.hi = self.c + (lo - self.c) * self.s, self.c + (hi - self.c) * self.s

    def inside(self, p: np.ndarray) -> np.ndarray:
        return self.solid(self.c + (p - self.c) / self.s)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        out, tries = [], 0
        while sum(len(o) for o in out) < n:
            tries += 1
            if tries > 200:
                raise InputError("the shape's solid is too thin to sample", field="goal")
            cand = rng.uniform(self.lo, self.hi, size=(4 * n, 3))
            out.append(cand[self.inside(cand)])
        return np.concatenate(out)[:n]

    def surface(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Solid points one SHELL step from outside along +-x, +-y or +z (the face on the table is unseen)."""
        out, tries = [], 0
        steps = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], dtype=np.float64) * SHELL
        while sum(len(o) for o in out) < n:
            tries += 1
            if tries > 50:
                break
            pts = self.sample(8 * n, rng)
            outside = np.zeros(len(pts), dtype=bool)
            for s in steps:
                outside |= ~self.inside(pts + s)
            out.append(pts[outside])
        pts = np.concatenate(out)
        return pts[:n]


def smooth_goal(prior: PriorResult, cells, *, points: int = GOAL_POINTS, seed: int = 0) -> SmoothGoal:
    """The smooth goal for a plan of ``cells`` (the balls' volume) and the ``prior`` it came from (the shape)."""
    solid, how = prior_solid(prior)
    cells = [tuple(int(v) for v in c) for c in cells]
    lattice = _lattice()
    inside = solid(lattice)
    if not inside.any():
        raise InputError(f"the prior's shape '{prior.name}' is empty", field="prior", value=prior.name)
    v_shape = float(inside.sum()) * VOLUME_STEP ** 3
    v_clay = len(cells) * BALL_VOLUME
    r = v_clay / v_shape
    body = lattice[inside]
    lo, hi = body.min(0) - VOLUME_STEP / 2, body.max(0) + VOLUME_STEP / 2
    centre = (lo + hi) / 2
    footprint = float(np.max(hi[:2] - lo[:2]))
    # the family s_h between r^(1/3) (isotropic) and 1 (footprint kept), kept inside the grid's workspace
    s_max_h = WORKSPACE / max(footprint, 1e-9)
    s_max_z = WORKSPACE / max(float(hi[2]), 1e-9)
    s_lo, s_hi = sorted((1.0, r ** (1.0 / 3.0)))
    s_lo = max(s_lo, math.sqrt(r / s_max_z))  # s_z = r / s_h^2 <= s_max_z
    s_hi = min(s_hi, s_max_h)
    if s_lo > s_hi:  # cannot fit: the widest allowed shape, as tall as it must be
        s_lo = s_hi
    fit_rng = make_rng(seed, "goal-fit")
    balls = ideal_balls(cells, fit_rng)
    balls = balls[fit_rng.choice(len(balls), FIT_POINTS, replace=len(balls) < FIT_POINTS)]
    # one uniform sample of the unscaled solid, scaled for every member: the members are compared on the
    # same points, so the choice does not follow sampling noise
    unit = _Scaled(solid, centre, lo, hi, 1.0, 1.0).sample(FIT_POINTS, fit_rng)
    base = np.array([centre[0], centre[1], 0.0])
    from pipeline.geometry.distances import emd

    best = None
    for s_h in np.linspace(s_lo, s_hi, FIT_STEPS):
        s_z = min(r / s_h ** 2, s_max_z)
        member = base + (unit - base) * np.array([s_h, s_h, s_z])
        cost = emd(member, balls, method="exact")
        if best is None or cost < best[0] - 1e-12:
            best = (cost, float(s_h), float(s_z))
    cd, s_h, s_z = best
    scaled = _Scaled(solid, centre, lo, hi, s_h, s_z)
    rng = make_rng(seed, "goal-sample")
    cloud = scaled.sample(int(points), rng).astype(np.float32)
    surface = scaled.surface(SURFACE_POINTS, rng).astype(np.float32)
    made = {"method": "prior shape scaled to the planned clay's volume", "prior": prior.name,
            "prior_backend": prior.backend, "solid": how, "params": dict(prior.params),
            "balls": len(cells), "volume_m3": v_clay, "shape_volume_m3": v_shape,
            "scale_xy": round(s_h, 4), "scale_z": round(s_z, 4), "centre_m": [round(float(v), 6) for v in centre[:2]],
            "volume_ratio": round(s_h * s_h * s_z / r, 4) if r > 0 else None,
            "fit_emd_mm": round(cd * 1000, 3), "points": int(points), "seed": int(seed)}
    return SmoothGoal(cloud=cloud, surface=surface, made=made)


@lru_cache(maxsize=32)
def _goal_cached(prompt: str, prior_name: str, seed: int, cells: tuple) -> SmoothGoal:
    from . import shape_prior

    return smooth_goal(shape_prior(prompt, name=prior_name, seed=seed), list(cells), seed=seed)


def goal_for(prompt: str, cells, *, prior: str = "templates", seed: int = 0) -> SmoothGoal:
    """The smooth goal of ``prompt`` (through the named prior) for a plan of ``cells`` (memoised per
    process; treat the arrays as read-only)."""
    key = tuple(sorted(tuple(int(v) for v in c) for c in cells))
    return _goal_cached(prompt, prior, int(seed), key)
