"""A shape's bars: the local direction of its x-y footprint, where it is longer than wide.

The smooth goal of an X is two crossing bars, a line one bar. Around a point (x, y), the goal's points
within ``radius`` give the bar's axis (the principal axis of their x-y spread) and how elongated the
footprint is there (the long/short ratio of the spread); where the ratio is at least BAR_ELONGATED the
point is on a bar. Where two bars cross (the X's centre) the spread is round and no axis is given.
"""

from __future__ import annotations

import math

import numpy as np

BAR_RADIUS = 0.012  # m: the goal's points within this x-y distance of a point give its bar's axis
BAR_ELONGATED = 1.5  # a point is on a bar where the goal's x-y spread about it is this much longer than wide


def bar_axis(goal: np.ndarray, x: float, y: float, radius: float = BAR_RADIUS) -> tuple[float, float]:
    """The goal's (N, 3) m local bar at (x, y): (angle of its x-y principal axis, rad; its spread's
    long/short ratio) over the goal points within ``radius``; (0, 1) where fewer than three lie there."""
    g = np.asarray(goal, np.float64)
    near = g[np.hypot(g[:, 0] - x, g[:, 1] - y) < radius, :2]
    if len(near) < 3:
        return 0.0, 1.0
    q = near - near.mean(0)
    w, v = np.linalg.eigh(q.T @ q)
    return float(math.atan2(v[1, 1], v[0, 1])), float(w[1] / max(w[0], 1e-12))
