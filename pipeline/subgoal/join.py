"""Sub-goals that join the clay's pieces (the rule-based reasoner's first answer to the sub-goal role).

Balls the plan puts on a diagonal (the X) rest 2.1 cm apart centre to centre and 1.5 cm wide: the
placement leaves them separate, and the whole-shape distance barely changes when two of them join.
A sculptor joins them first. When the perceived clay is in more pieces than the shape
(``PieceCounter`` of pipeline.subgoal.search on both), each cluster within ``max_gap`` of another
piece is lengthened toward it: the horizontal direction from its centroid to the centroid of the
other piece's cluster nearest to it (balls' centres lie on the shape's bars), weight 1 (the paper's lengthen doubles the extent along it). The action is
a squeeze across that direction (the clay flows along it, into the gap, and up; a later flatten
presses it down and wider). Nearest gaps come first. A cluster already taller than it is wide across
the direction is left to the distance search (its next squeeze would only raise it: it needs a
press first).
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.modify import Modification
from pipeline.world.base import CELL_SIZE

from .search import PieceCounter, _key, support_height, top_height

JOIN_WEIGHT = 1.0


def join_modifications(clusters: np.ndarray, template: np.ndarray, *, exclude=(),
                       max_gap: float = CELL_SIZE, weight: float = JOIN_WEIGHT) -> list[Modification]:
    """Lengthenings (nearest gap first) that join the pieces of clusters (K, P, 3) m when they are more
    than the template's (T, 3) m pieces; [] when the clay has no more pieces than the shape. None of
    ``exclude`` (modifications, or their dicts) is proposed."""
    from scipy.spatial import cKDTree

    cl = np.asarray(clusters, np.float64)
    k, p, _ = cl.shape
    tmpl = np.asarray(template, np.float64)
    pts = cl.reshape(-1, 3)
    labels, real = PieceCounter(cl).labels(pts)
    if int(real.sum()) <= PieceCounter(tmpl)(tmpl):
        return []
    skip = {_key(m if isinstance(m, Modification) else Modification.from_dict(m)) for m in exclude}
    found: list[tuple[float, Modification]] = []
    for c in range(k):
        piece = int(np.bincount(labels[c * p:(c + 1) * p]).argmax())
        if not real[piece]:
            continue
        mask = (labels != piece) & real[labels]
        if not mask.any():
            continue
        dist, idx = cKDTree(pts[mask]).query(cl[c])
        i = int(np.argmin(dist))
        if dist[i] > max_gap:
            continue
        near = int(np.flatnonzero(mask)[idx[i]]) // p  # the other piece's cluster nearest to this one
        v = cl[near, :, :2].mean(0) - cl[c, :, :2].mean(0)
        if float(np.hypot(*v)) < 1e-4:
            continue  # the other piece is straight above or below: a squeeze cannot reach it
        u = v / float(np.hypot(*v))
        across = float(np.ptp(cl[c, :, :2] @ np.array([-u[1], u[0]])))
        if top_height(cl[c]) - support_height(cl[c]) > across:
            continue
        mod = Modification(cluster=c, function="lengthen", direction=(float(u[0]), float(u[1]), 0.0),
                           weight=float(weight))
        if _key(mod) not in skip:
            found.append((float(dist[i]), mod))
    return [m for _, m in sorted(found, key=lambda t: t[0])]
