"""How many separate pieces a body of clay is in: connected components of its points.

Two points closer than ``link`` (metres) are joined; a piece is a connected set. Fragments with
fewer than ``min_points`` points (a few stray particles, a crumb) are not counted as pieces.
For the simulator's particles the link is measured, not assumed: pipeline.world.coupling.coupling_link
is the particle gap at which the simulator moves one body of clay with another (MPM moves clay that
shares grid nodes together): 6.6 mm at `ci`, 3.2 mm at `default`.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_cloud


def piece_labels(points, link: float) -> np.ndarray:
    """(P,) int64 piece label of each point of ``points`` (P, 3) m, linking points closer than ``link``;
    labels are numbered by piece size, 0 the largest."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    p = as_cloud(points, "points")
    if not (np.isfinite(link) and link > 0):
        raise ValueError(f"link must be a positive distance in metres, got {link!r}")
    n = len(p)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(p).query_pairs(float(link), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, raw = connected_components(graph, directed=False)
    sizes = np.bincount(raw)
    rank = np.empty(len(sizes), dtype=np.int64)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[raw]


def piece_sizes(points, link: float) -> list[int]:
    """Point counts of the pieces of ``points`` (P, 3), largest first."""
    labels = piece_labels(points, link)
    return sorted((int(c) for c in np.bincount(labels)), reverse=True) if len(labels) else []


def count_pieces(points, link: float, min_points: int = 1) -> int:
    """Number of pieces of ``points`` (P, 3) m holding at least ``min_points`` points each."""
    return sum(1 for s in piece_sizes(points, link) if s >= max(1, int(min_points)))
