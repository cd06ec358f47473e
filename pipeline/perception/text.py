"""The compact text form of the clusters for the LLM (paper: each point as 'point at (x, y, z)')."""

from __future__ import annotations

import re

import numpy as np

UNITS = {"mm": (1000.0, 1), "cm": (100.0, 2), "m": (1.0, 4)}  # unit -> (scale from metres, default decimals)


def _checked(clusters_llm, units: str) -> np.ndarray:
    if units not in UNITS:
        raise ValueError(f"units must be one of {sorted(UNITS)}, got {units!r}")
    c = np.asarray(clusters_llm, dtype=np.float64)
    if c.ndim != 3 or c.shape[2] != 3:
        raise ValueError(f"clusters_llm must be (K, L, 3), got shape {c.shape}")
    return c


def _fmt(v: float, dec: int) -> str:
    return f"{round(v, dec) + 0.0:.{dec}f}"  # + 0.0 turns -0.0 into 0.0


def clusters_to_text(clusters_llm, units: str = "mm", decimals: int | None = None, points: int | None = None) -> str:
    """Text listing every cluster of ``clusters_llm`` (K, L, 3) metres and its points.

    One header line (units, counts, order), then one line per cluster:
    ``cluster 0: point at (x, y, z), point at (x, y, z), ...``. Coordinates are in ``units`` ("mm":
    millimetres with 1 decimal by default, "cm": centimetres with 2, "m": metres with 4: all 0.1 mm),
    rounded half-to-even to ``decimals``; world frame, table top at z = 0. Cluster 0 is the bottom (DESIGN.md order).
    points: only the first ``points`` of each cluster (perception's points are in farthest-point order,
    so a prefix is itself a farthest-point sample).
    """
    c = _checked(clusters_llm, units)
    if points is not None:
        c = c[:, : max(1, int(points))]
    scale, default_dec = UNITS[units]
    dec = default_dec if decimals is None else int(decimals)
    vals = np.round(c * scale, dec) + 0.0  # + 0.0 turns -0.0 into 0.0
    lines = [f"Clay point cloud: {c.shape[0]} clusters x {c.shape[1]} points, coordinates in {units} "
             f"(x, y horizontal, z up from the table at z = 0); cluster 0 is the bottom, the last is the top."]
    for i, cl in enumerate(vals):
        pts = ", ".join(f"point at ({x:.{dec}f}, {y:.{dec}f}, {z:.{dec}f})" for x, y, z in cl)
        lines.append(f"cluster {i}: {pts}")
    return "\n".join(lines)


def clusters_summary_text(clusters_llm, units: str = "mm", decimals: int = 0) -> str:
    """The smallest text form: per cluster its centroid, its extent along x, y and z, and its principal
    axis (unit vector) with the clay's length along it, in ``units`` rounded to ``decimals``."""
    c = _checked(clusters_llm, units)
    scale = UNITS[units][0]
    lines = [f"Clay point cloud summarised: {c.shape[0]} clusters, coordinates in {units} (x, y horizontal, "
             "z up from the table at z = 0); for each cluster its centroid, the range it spans along x, y "
             "and z, and its principal axis (a unit vector) with its length along that axis; "
             "cluster 0 is the bottom, the last is the top."]
    for i, cl in enumerate(c * scale):
        centre = cl.mean(axis=0)
        lo, hi = cl.min(axis=0), cl.max(axis=0)
        _, _, vt = np.linalg.svd(cl - centre, full_matrices=False)
        axis = vt[0] * (1.0 if vt[0][np.argmax(np.abs(vt[0]))] >= 0 else -1.0)  # sign fixed: largest part positive
        proj = (cl - centre) @ axis
        f = lambda v: _fmt(float(v), decimals)  # noqa: E731
        lines.append(f"cluster {i}: centroid ({', '.join(f(v) for v in centre)}), "
                     + ", ".join(f"{n} {f(a)} to {f(b)}" for n, a, b in zip("xyz", lo, hi))
                     + f", axis ({', '.join(_fmt(float(v), 2) for v in axis)}) length {f(proj.max() - proj.min())}")
    return "\n".join(lines)


_POINT = re.compile(r"point at \(\s*([-+0-9.eE]+),\s*([-+0-9.eE]+),\s*([-+0-9.eE]+)\s*\)")


def text_to_clusters(text: str, units: str = "mm") -> np.ndarray:
    """Parse ``clusters_to_text`` output back to (K, L, 3) float64 metres (clusters must be equal size)."""
    if units not in UNITS:
        raise ValueError(f"units must be one of {sorted(UNITS)}, got {units!r}")
    scale = UNITS[units][0]
    rows = [line for line in text.splitlines() if line.startswith("cluster ")]
    clusters = [[tuple(float(v) for v in m.groups()) for m in _POINT.finditer(line)] for line in rows]
    return np.array(clusters, dtype=np.float64) / scale
