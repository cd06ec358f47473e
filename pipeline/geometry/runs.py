"""Runs of a cloud along a horizontal axis: what a pair of fingertips closing along it would meet."""

from __future__ import annotations

import math

import numpy as np


def axis_run(points, point, rz: float, *, across: float, height: float, gap: float,
             max_offset: float | None = None) -> tuple[float, float] | None:
    """The contiguous run of ``points`` (M, 3) m along the horizontal axis (cos rz, sin rz, 0) through
    ``point``: of the points within ``across`` of the axis horizontally and ``height`` of ``point`` in z,
    those linked by gaps under ``gap`` to the one nearest ``point`` along the axis, as (first, last) in
    metres along the axis from ``point``. None when no point is in that slab, or (with ``max_offset``)
    when the nearest one is farther than that from ``point`` along the axis."""
    u = np.array([math.cos(rz), math.sin(rz), 0.0])
    v = np.array([-u[1], u[0], 0.0])
    rel = np.asarray(points, np.float64) - np.asarray(point, np.float64)
    t = np.sort(rel[(np.abs(rel @ v) < across) & (np.abs(rel[:, 2]) < height)] @ u)
    if len(t) == 0:
        return None
    i = int(np.argmin(np.abs(t)))
    if max_offset is not None and abs(t[i]) > max_offset:
        return None
    lo = hi = i
    while lo > 0 and t[lo] - t[lo - 1] < gap:
        lo -= 1
    while hi < len(t) - 1 and t[hi + 1] - t[hi] < gap:
        hi += 1
    return float(t[lo]), float(t[hi])
