"""Uniform downsampling of a cloud to an exact size: farthest point sampling, padding when too few."""

from __future__ import annotations

import numpy as np

from ._checks import as_cloud

# Standard deviation (metres) of the jitter added to points duplicated to pad a small cluster.
PAD_JITTER = 1e-4


def farthest_point_sampling(points, n: int, *, start: int | None = None) -> np.ndarray:
    """Indices of ``n`` points of ``points`` (P, 3) chosen by farthest point sampling: (n,) int64.

    Each pick is the point farthest from all points picked so far, so the sample covers the cloud
    evenly. ``start``: the first index; None picks the point farthest from the centroid, which makes
    the result deterministic without a seed. The first ``k`` indices are themselves the FPS sample of
    size ``k`` (a prefix property the 50-point LLM view uses). Needs 1 <= n <= P.
    """
    p = as_cloud(points, "points")
    if not 1 <= n <= len(p):
        raise ValueError(f"n must be in 1..{len(p)} (the number of points), got {n}")
    if start is None:
        start = int(np.argmax(((p - p.mean(0)) ** 2).sum(1)))
    idx = np.empty(n, dtype=np.int64)
    idx[0] = start
    dist = ((p - p[start]) ** 2).sum(1)
    for i in range(1, n):
        j = int(np.argmax(dist))
        idx[i] = j
        np.minimum(dist, ((p - p[j]) ** 2).sum(1), out=dist)
    return idx


def farthest_point_sampling_reference(points, n: int, *, start: int | None = None) -> np.ndarray:
    """Pure-Python FPS (loops over points, recomputing min distances to the picked set): (n,) int64."""
    p = [tuple(float(v) for v in q) for q in as_cloud(points, "points")]
    if start is None:
        c = [sum(q[d] for q in p) / len(p) for d in range(3)]
        start = max(range(len(p)), key=lambda i: sum((p[i][d] - c[d]) ** 2 for d in range(3)))
    picked = [start]
    while len(picked) < n:
        best, best_d = -1, -1.0
        for i, q in enumerate(p):
            d = min(sum((q[k] - p[j][k]) ** 2 for k in range(3)) for j in picked)
            if d > best_d:
                best, best_d = i, d
        picked.append(best)
    return np.array(picked, dtype=np.int64)


def resample_to(points, n: int, rng: np.random.Generator, *, jitter: float = PAD_JITTER) -> np.ndarray:
    """Exactly ``n`` points from ``points`` (P, 3): (n, 3) float32, metres.

    P >= n: farthest point sampling (start chosen by ``rng``). P < n: all P points (in FPS order),
    then n - P points drawn with replacement from them, each moved by Gaussian jitter of standard
    deviation ``jitter`` metres (default 0.1 mm) so no two points coincide exactly.
    """
    p = as_cloud(points, "points")
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if len(p) >= n:
        return p[farthest_point_sampling(p, n, start=int(rng.integers(len(p))))].astype(np.float32)
    order = farthest_point_sampling(p, len(p), start=int(rng.integers(len(p))))
    extra = p[rng.integers(len(p), size=n - len(p))] + rng.normal(0.0, jitter, size=(n - len(p), 3))
    return np.concatenate([p[order], extra]).astype(np.float32)


def sampling_step(points, quantile: float = 0.5) -> float:
    """A cloud's (P, 3) sampling step, metres: the ``quantile`` of its points' nearest-neighbour
    distances (0.5: the typical step; 0.9: the coarsest steps, where an uneven sample is sparse);
    0 for fewer than two points."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, np.float64)
    if len(pts) < 2:
        return 0.0
    d, _ = cKDTree(pts).query(pts, k=2)
    return float(np.quantile(d[:, 1], quantile))
