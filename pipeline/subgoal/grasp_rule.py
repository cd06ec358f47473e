"""The geometric rule that turns a modification into a grasp (no learning): the baseline a learned
action model is measured against, chosen with ``TrialConfig.grasps = "rule"``.

For cluster c (state S, sub-goal G, both (P, 3) metres) the fingertips close at S's centroid (x, y),
at its centroid's height (no lower than the world's lowest grasp), along the horizontal direction
the modification narrows the cluster, to the width it asks for there:
- thin across a direction v: along v's horizontal perpendicular, to G's extent along it, but no
  narrower than MIN_SQUEEZE of S's extent there;
- shorten along a horizontal u: along u, to G's extent along u, no narrower than MIN_SQUEEZE of S's
  (a sculptor narrows clay in steps: a stack squeezed to half its width at once buckles, as a
  column did at `ci`, seed 1: 136% farther from its goal after one such squeeze);
- lengthen along a horizontal u: across u, to S's extent across u shrunk by the length gained (clay
  keeps its volume: a squeeze across is what makes it longer);
- lengthen along z (taller): along S's wider horizontal axis (the clay keeps its footprint's shape,
  so the squeeze narrows it most where it is widest), to its extent there over sqrt of the height
  gained;
- flatten (a world that cannot press): along S's narrower horizontal axis, to 90% of its extent.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.geometry.modify import GROW, Modification
from pipeline.world.base import ACTION_BOUNDS, Grasp, wrap_rz

EXTENT_QUANTILES = (0.02, 0.98)  # a cluster's width: the span between these quantiles across the axis
MIN_SQUEEZE = 0.7  # thin and shorten: fingertips close to no less than this share of the cluster's width


def cluster_width(points: np.ndarray, axis: np.ndarray) -> float:
    """The points' (P, 3) horizontal extent along ``axis``: the span of their EXTENT_QUANTILES (the full
    span follows the capture's outliers: a settled ball 14.4 mm wide spans 15.1-16.5 mm in its perceived
    256-point cluster at `default`, and 14.1-15.1 mm between these quantiles)."""
    lo, hi = np.quantile(np.asarray(points, np.float64)[:, :2] @ axis, EXTENT_QUANTILES)
    return float(hi - lo)


def _narrow_axis(points: np.ndarray) -> np.ndarray:
    q = np.asarray(points, np.float64)[:, :2]
    q = q - q.mean(0)
    w, v = np.linalg.eigh(q.T @ q)
    return v[:, 0]


def grasp_for(mod: Modification, state: np.ndarray, goal: np.ndarray, z_min: float = 0.0) -> Grasp:
    """The grasp that makes modification ``mod`` of cluster ``state`` (P, 3) into ``goal`` (P, 3), by the
    rule in the module docstring; clipped to ACTION_BOUNDS."""
    s = np.asarray(state, np.float64)
    d_vec = np.asarray(mod.direction, np.float64)
    horizontal = float(np.hypot(d_vec[0], d_vec[1]))
    u = d_vec[:2] / horizontal if horizontal > 1e-6 else None
    if mod.function == "thin" and u is not None:
        axis = np.array([-u[1], u[0]])
        width = max(cluster_width(goal, axis), MIN_SQUEEZE * cluster_width(s, axis))
    elif mod.function == "shorten" and u is not None:
        axis = u
        width = max(cluster_width(goal, axis), MIN_SQUEEZE * cluster_width(s, axis))
    elif mod.function == "lengthen" and u is not None:
        axis = np.array([-u[1], u[0]])
        width = cluster_width(s, axis) / (1.0 + GROW * float(mod.weight))
    elif mod.function == "lengthen":
        axis = _narrow_axis(s)
        axis = np.array([-axis[1], axis[0]])
        width = cluster_width(s, axis) / math.sqrt(1.0 + GROW * float(mod.weight))
    else:
        axis = _narrow_axis(s)
        width = 0.9 * cluster_width(s, axis)
    lo = {k: b[0] for k, b in ACTION_BOUNDS.items()}
    hi = {k: b[1] for k, b in ACTION_BOUNDS.items()}
    c = s.mean(0)
    return Grasp(x=float(np.clip(c[0], lo["x"], hi["x"])), y=float(np.clip(c[1], lo["y"], hi["y"])),
                 z=float(np.clip(max(c[2], z_min), lo["z"], hi["z"])),
                 rz=wrap_rz(math.atan2(float(axis[1]), float(axis[0]))),
                 d=float(np.clip(width, lo["d"], hi["d"])))
