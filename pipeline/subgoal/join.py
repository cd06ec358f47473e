"""Sub-goals that join the clay's pieces (the rule-based reasoner's first answers to the sub-goal role).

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

The cameras stop telling the pieces apart before they join: at `default` the simulator couples clay
closer than 3.2 mm, and the perceived surface closes slits of 3-5 mm, so the count above says one piece
while seams are still open (without the pass below, the X's pipeline trial ended in 4 pieces so). What
the cameras do see is which balls were never worked: a ball just placed is as wide across its bar as a
ball (15-17 mm in the 50-point view) and as tall (15 mm), a squeezed one is narrower (10-13 mm) and
taller, a pressed one lower (9-12 mm). So the reasoner's first answer is the join pass
(``bar_lengthenings``, after the oracle's ``pipeline.runner.oracle.join_passes``: squeeze every ball of
a bar across it, then press): every ball on one of the goal's bars (pipeline.geometry.bars) that is
still that wide (FRESH_WIDTH) and that tall (FRESH_TOP) is lengthened along the bar, once, until the
first of them is pressed. Once: the balls that read wider than the bar after one squeeze, squeezed
again, took 17 of the 24 steps at `default` and left none to press. Until a press: a press spreads its
neighbours too (at `ci` squeezed end balls read 14 mm wide again after their neighbours' presses and
were squeezed again, in vain, four times). Only balls alone in their column whose neighbours in the plan
are all diagonal: neighbours side by side touch when placed, diagonal ones rest 6 mm apart (of the
paper's eight shapes, the X's balls; in the flower, whose balls touching side by side have diagonal
neighbours too, every such squeeze swept the other petals and was refused).
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.bars import BAR_ELONGATED, bar_axis
from pipeline.geometry.modify import Modification
from pipeline.world.base import CELL_SIZE, cell_center

from .search import PieceCounter, _key, excluded_keys, support_height, top_height

JOIN_WEIGHT = 1.0
FRESH_WIDTH = 0.92  # a ball is not yet worked while it is wider across its bar than this share of a cell
FRESH_TOP = 0.8  # ... and its top stands higher than this share of a cell (a pressed one is lower)
SLAB = 0.3  # its width: over the points within this share of a cell along the bar from the ball's centre
SLAB_ACROSS = 0.75  # ... and this share across (the clay of the other bar stays out)
DISC = 0.4  # its top: the 90th percentile height of the points within this share of a cell of its centre


def join_modifications(clusters: np.ndarray, template: np.ndarray, *, exclude=(),
                       max_gap: float = CELL_SIZE, weight: float = JOIN_WEIGHT,
                       volume: str = "kept") -> list[Modification]:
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
    skip = excluded_keys(exclude)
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
                           weight=float(weight), volume=volume)
        if _key(mod) not in skip:
            found.append((float(dist[i]), mod))
    return [m for _, m in sorted(found, key=lambda t: t[0])]


def slab_width(points: np.ndarray, centre: np.ndarray, u: np.ndarray) -> float | None:
    """The extent (m) across the horizontal unit direction ``u`` of the points (N, 3) in the slab about
    ``centre`` (2,) along it (SLAB, SLAB_ACROSS of a cell); None where fewer than three lie there."""
    q = np.asarray(points, np.float64)[:, :2] - centre
    along, across = q @ u, q @ np.array([-u[1], u[0]])
    slab = (np.abs(along) < SLAB * CELL_SIZE) & (np.abs(across) < SLAB_ACROSS * CELL_SIZE)
    return float(np.ptp(across[slab])) if slab.sum() >= 3 else None


def unworked_balls(clusters: np.ndarray, goal: np.ndarray, cells) -> list[tuple[tuple[int, int], float]]:
    """The planned balls (``cells``, [i, j, k]) on the goal's (N, 3) m bars that the perceived clusters
    (K, P, 3) m show still as placed (module docstring): [((i, j), bar angle rad)], in column order; []
    once any of them is pressed (lower than FRESH_TOP)."""
    pts = np.asarray(clusters, np.float64).reshape(-1, 3)
    planned = {(int(c[0]), int(c[1]), int(c[2])) for c in cells}
    columns = {(i, j) for i, j, _ in planned}
    seen = []  # (ball, bar angle, width across it, top) of every ball of a bar the clay is seen at
    for i, j in sorted(columns):
        if any((i, j, k) in planned for k in range(1, 5)) or (i, j, 0) not in planned:
            continue  # a stack: its layers are the distance search's
        if any((i + di, j + dj, 0) in planned for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))):
            continue  # it touches a neighbour side by side: not a ball alone on a diagonal
        if not any((i + di, j + dj, 0) in planned for di in (-1, 1) for dj in (-1, 1)):
            continue
        centre = np.asarray(cell_center((i, j, 0)), np.float64)[:2]
        angle, ratio = bar_axis(goal, float(centre[0]), float(centre[1]))
        if ratio < BAR_ELONGATED:
            continue  # where bars cross (the X's centre) there is no one direction to lengthen
        width = slab_width(pts, centre, np.array([np.cos(angle), np.sin(angle)]))
        disc = np.hypot(*(pts[:, :2] - centre).T) < DISC * CELL_SIZE
        if width is None or disc.sum() < 3:
            continue  # no clay seen there
        seen.append(((i, j), angle, width, float(np.percentile(pts[disc, 2], 90))))
    if any(top <= FRESH_TOP * CELL_SIZE for *_, top in seen):
        return []  # pressing has begun: the pass is over
    return [(ball, angle) for ball, angle, width, _ in seen if width > FRESH_WIDTH * CELL_SIZE]


def bar_lengthenings(clusters: np.ndarray, goal: np.ndarray, cells, *, exclude=(),
                     weight: float = JOIN_WEIGHT, volume: str = "kept") -> list[Modification]:
    """Lengthenings along the goal's bar of the cluster nearest each ball that ``unworked_balls`` finds
    (module docstring), in column order, one per cluster; none of ``exclude`` is proposed."""
    cl = np.asarray(clusters, np.float64)
    centroids = cl[:, :, :2].mean(1)
    skip = excluded_keys(exclude)
    out, used = [], set()
    for (i, j), angle in unworked_balls(cl, goal, cells):
        centre = np.asarray(cell_center((i, j, 0)), np.float64)[:2]
        c = int(np.argmin(np.hypot(*(centroids - centre).T)))
        mod = Modification(cluster=c, function="lengthen", direction=(float(np.cos(angle)), float(np.sin(angle)), 0.0),
                           weight=float(weight), volume=volume)
        if c not in used and _key(mod) not in skip:
            out.append(mod)
            used.add(c)
    return out
