"""Does a predicted grasp act on its sub-goal? A check before a learned grasp is executed.

A grasp from the action model is executed only when it could make the change the sub-goal asks of
its cluster (state S, sub-goal G, both (P, 3) metres):
- reach: the fingertip midpoint lies over the cluster, within its horizontal radius (the largest x-y
  distance of its points from its centroid) plus REACH_MARGIN;
- contact: both fingertips close on the cluster: along the closing axis, the cluster reaches past
  each fingertip's final position (d/2 either side of the midpoint), so the grasp squeezes it rather
  than pushing it aside with one fingertip;
- extent: the fingertips close to no less than MIN_D_SHARE of the sub-goal cluster's extent along the
  closing axis (the sub-goal asks for that width, not a pinch through it);
- isolation (with the whole clay): the clay the fingertip plates push (all of it within half a plate
  width of the closing axis, half a plate height of z and half the full opening of the grasp point:
  the plates open just clear of the clay and close on everything between) spans no more than the
  cluster plus ISOLATION_MARGIN along the axis, so the squeeze acts on the sub-goal's cluster and not
  on the clay around it (a chair's whole seat, a column's other half: a run that merely looks
  separate, across a gap between two balls, is pushed all the same);
- direction: a squeeze narrows clay along its closing axis, so the closing axis must lie within
  MAX_ANGLE of the horizontal direction the sub-goal narrows the cluster most: the eigenvector of the
  smallest eigenvalue of cov_xy(G) - cov_xy(S) (thin across a direction, shorten along it and
  lengthen along it all have one). Where the sub-goal changes the horizontal spread in every direction
  alike (flatten; eigenvalues within ISOTROPIC of each other), the direction is not checked.
The check is the pipeline's (documented in the README); a rejected grasp is logged with its reason.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.world.base import Grasp
from pipeline.world.config import GripperConfig

REACH_MARGIN = 0.002  # m
MAX_ANGLE = math.radians(30.0)
MIN_D_SHARE = 0.6
ISOLATION_MARGIN = 0.006  # m
# m, the simulator's fingertip plate (width, height) and full opening (a robot passes its own)
PLATE = (GripperConfig.plate_width, GripperConfig.plate_height)
OPEN_WIDTH = GripperConfig.open_width
ISOTROPIC = 0.25  # eigenvalue gap under this share of the largest |eigenvalue|: no preferred direction


def narrowing_direction(state: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
    """The unit x-y direction along which ``goal`` (P, 3) is narrower than ``state`` (P, 3) the most, or
    None where the change of horizontal spread has no preferred direction."""
    s = np.asarray(state, np.float64)[:, :2]
    g = np.asarray(goal, np.float64)[:, :2]
    delta = np.cov(g.T) - np.cov(s.T)
    w, v = np.linalg.eigh(delta)
    scale = float(np.abs(w).max())
    if scale < 1e-12 or (w[1] - w[0]) < ISOTROPIC * scale:
        return None
    return v[:, 0]


def swept_extent(clay: np.ndarray, grasp: Grasp, plate: tuple[float, float] = PLATE,
                 open_width: float = OPEN_WIDTH) -> tuple[float, float] | None:
    """(first, last), m along the closing axis from the grasp point, of the clay (M, 3) the closing plates
    push: in the slab they sweep (half a plate width across the axis, half a plate height about z) and
    within half the opening of the grasp point (the plates open just clear of the clay there and close
    on everything between); None when the slab holds no clay."""
    u = np.array([math.cos(grasp.rz), math.sin(grasp.rz), 0.0])
    v = np.array([-u[1], u[0], 0.0])
    rel = np.asarray(clay, np.float64) - np.array([grasp.x, grasp.y, grasp.z])
    t = rel @ u
    inside = (np.abs(rel @ v) < plate[0] / 2) & (np.abs(rel[:, 2]) < plate[1] / 2) & (np.abs(t) < open_width / 2)
    if not inside.any():
        return None
    return float(t[inside].min()), float(t[inside].max())


def check_grasp(grasp: Grasp, state: np.ndarray, goal: np.ndarray, clay: np.ndarray | None = None,
                plate: tuple[float, float] = PLATE, open_width: float = OPEN_WIDTH) -> str | None:
    """None when ``grasp`` can make the change from cluster ``state`` to ``goal`` (module docstring), else
    the reason it cannot, in one line. ``clay``: all the clay's points (M, 3), for the isolation check;
    ``plate`` (width, height) and ``open_width``, m: the gripper's."""
    s = np.asarray(state, np.float64)
    centre = s[:, :2].mean(0)
    radius = float(np.hypot(*(s[:, :2] - centre).T).max())
    off = float(np.hypot(grasp.x - centre[0], grasp.y - centre[1]))
    if off > radius + REACH_MARGIN:
        return (f"the grasp point is {off * 1000:.1f} mm from the cluster's centre, outside its reach "
                f"({(radius + REACH_MARGIN) * 1000:.1f} mm)")
    axis = np.array([math.cos(grasp.rz), math.sin(grasp.rz)])
    t = (s[:, :2] - np.array([grasp.x, grasp.y])) @ axis
    if grasp.d >= float(np.ptp(t)):
        return (f"the fingertips close to {grasp.d * 1000:.1f} mm, wider than the cluster "
                f"({float(np.ptp(t)) * 1000:.1f} mm)")
    if t.min() > -grasp.d / 2 or t.max() < grasp.d / 2:
        return (f"one fingertip closes outside the cluster (it spans {t.min() * 1000:.1f} to {t.max() * 1000:.1f} mm "
                f"about the grasp point along the closing axis, the fingertips stop at +-{grasp.d * 500:.1f} mm)")
    goal_extent = float(np.ptp(np.asarray(goal, np.float64)[:, :2] @ axis))
    if grasp.d < MIN_D_SHARE * goal_extent:
        return (f"the fingertips close to {grasp.d * 1000:.1f} mm, under {MIN_D_SHARE:.0%} of the sub-goal's "
                f"{goal_extent * 1000:.1f} mm along the closing axis")
    want = narrowing_direction(s, goal)
    if want is not None:
        angle = math.acos(min(1.0, abs(float(axis @ want))))
        if angle > MAX_ANGLE:
            return (f"the closing axis is {math.degrees(angle):.0f} degrees from the direction the sub-goal "
                    f"narrows the cluster (at most {math.degrees(MAX_ANGLE):.0f})")
    if clay is not None:
        run = swept_extent(clay, grasp, plate, open_width)
        if run is not None and (run[1] - run[0]) > float(np.ptp(t)) + ISOLATION_MARGIN:
            return (f"the plates would sweep {(run[1] - run[0]) * 1000:.1f} mm of clay along the closing axis, "
                    f"the cluster is {float(np.ptp(t)) * 1000:.1f} mm: the squeeze would move the clay around it")
    return None


WHOLE_RUN_SHARE = (0.6, 0.95)  # a widened squeeze closes to this range of the swept run's width


def squeeze_whole_run(grasp: Grasp, state: np.ndarray, clay: np.ndarray | None, plate: tuple[float, float] = PLATE,
                      open_width: float = OPEN_WIDTH) -> Grasp | None:
    """The squeeze ``grasp`` of cluster ``state`` (P, 3) widened to all the clay (M, 3) its plates sweep: centred
    on the swept run (``swept_extent``), closing it by the share the grasp closes the cluster (its d over the
    cluster's extent along the closing axis, within WHOLE_RUN_SHARE); None where the plates sweep no more than
    the cluster plus ISOLATION_MARGIN (the grasp itself is that squeeze). A tower's layer is one such run: a
    sculptor narrows the layer, not one flank of it."""
    if clay is None or not len(clay):
        return None
    run = swept_extent(clay, grasp, plate, open_width)
    axis = np.array([math.cos(grasp.rz), math.sin(grasp.rz)])
    t = (np.asarray(state, np.float64)[:, :2] - np.array([grasp.x, grasp.y])) @ axis
    extent = float(np.ptp(t))
    if run is None or extent <= 0 or (run[1] - run[0]) <= extent + ISOLATION_MARGIN:
        return None
    share = float(np.clip(grasp.d / extent, *WHOLE_RUN_SHARE))
    mid = 0.5 * (run[0] + run[1])
    return Grasp(x=float(grasp.x + mid * axis[0]), y=float(grasp.y + mid * axis[1]), z=grasp.z, rz=grasp.rz,
                 d=share * (run[1] - run[0]))
