"""Geometric sub-goal search (the rule-based reasoner's answer to the sub-goal role).

Greedy: with the template aligned to the clay, try every cluster x function x direction x weight in
CANDIDATES on the (K, L, 3) clusters, keep the one that lowers the chamfer distance clay-to-template
most, apply it, repeat up to ``max_modifications`` times. It stops ('done') when the best candidate
improves the distance by less than ``margin`` (relative) or less than ``min_gain_m`` (metres); with
``step_margin`` (e.g. STEP_MARGIN) the answer's modifications must gain ``margin`` together and each
``step_margin``.

Each candidate is scored by what the robot's action would make of the cluster, ``expected_effect``: in the
default volume-kept form (DESIGN.md "Sub-goals") the modification itself; in the paper's form
(``volume="paper"``) the paper's modification with the clay's volume kept (a press spreads what it lowers,
by the square root of the height it takes off what the clay rests on; a squeeze raises what it narrows),
where the paper's functions move points along one axis only. Candidates are single clusters and, with
``groups``, the layers, bars and whole shape of pipeline.geometry.groups, modified as one body.

The search lowers the distance raised by ``topology_weight`` of itself for each piece the clay is in
beyond the template's own (``PieceCounter``: connected parts of the perceived points, linked within a
few of their sampling steps): the whole-shape distance barely notices two balls of an X joining, but
the shape is one piece, and a lengthening that closes the gap between them is what a sculptor does.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pipeline.geometry.distances import chamfer
from pipeline.geometry.modify import Modification, apply_modification

AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
DIAGONALS = ((0.7071067811865476, 0.7071067811865476, 0.0), (0.7071067811865476, -0.7071067811865476, 0.0))
CANDIDATE_DIRECTIONS = {
    "lengthen": AXES + DIAGONALS,  # diagonal bars (the X) lengthen along a diagonal, into the gaps between balls
    "shorten": AXES[:2] + DIAGONALS,  # lowering is flatten's (a press); a vertical shorten would ask a grasp for it
    "thin": AXES[:2] + DIAGONALS,  # diagonal bars (the X) thin across a diagonal
    "flatten": ((0.0, 0.0, -1.0),),
}
WEIGHTS = (0.25, 0.5, 1.0)
TOP_QUANTILE = 0.9  # a cluster's top: perceived points scatter above the surface, the maximum is an outlier
GROUND_CROP = 0.005  # m: a cluster whose lowest perceived point is under this rests on the table
TOPOLOGY_WEIGHT = 0.1  # each piece beyond the template's adds this share of the distance to the objective
LINK_STEPS = 1.5  # perceived points closer than this many sampling steps are one piece
MIN_PIECE_SHARE = 0.02  # parts with fewer than this share of the points are noise, not pieces
# A step_margin for the rule reasoner (its subgoal_step_margin option; off by default): each of an answer's (up to
# 3) modifications must gain a third of the 2% the answer must gain together. Per step alone, a stack whose every
# cluster is a little off (the chair, the pottery: about 1.5-2% a modification) is not sculpted (BENCHMARKS.md).
STEP_MARGIN = 0.0067


@dataclass
class SearchResult:
    """modifications: chosen in order; distances: chamfer (m) before and after each one."""

    done: bool
    modifications: list[Modification]
    distances: list[float]


def expected_stack(clusters: np.ndarray, mod: Modification) -> np.ndarray:
    """A copy of ``clusters`` (K, P, 3) with ``mod``'s clusters as clay would take the modification: the
    volume-kept form as it is (pipeline.geometry.modify.apply_modification), the paper's form through
    ``expected_effect`` (one cluster at a time: the paper's form has no groups)."""
    if mod.volume == "kept":
        return apply_modification(clusters, mod)
    out = np.array(clusters, dtype=np.float64, copy=True)
    for c in mod.indices:
        out[c] = expected_effect(out[c], replace(mod, cluster=c))
    return out


def expected_effect(cluster: np.ndarray, mod: Modification) -> np.ndarray:
    """The cluster (P, 3) after ``mod`` as clay would take it. The volume-kept form: the modification itself.
    The paper's form: the paper's modification, then the axes it
    leaves alone scaled so that the volume stays (offsets from the centroid; heights above the cluster's
    floor). flatten by h1/h0: x-y by sqrt(h0/h1); thin by s across a direction: heights by 1/s; shorten
    by s along a horizontal u: heights by 1/s, along z: x-y by 1/sqrt(s); lengthen by g along a
    horizontal u: the horizontal perpendicular by 1/g, along z: x-y by 1/sqrt(g). The cluster keeps
    resting on its floor."""
    from pipeline.geometry.modify import GROW, SHRINK

    if mod.volume == "kept":
        return apply_modification(np.asarray(cluster)[None], replace(mod, cluster=0))[0]
    floor0 = float(np.asarray(cluster)[:, 2].min())
    out = apply_modification(cluster[None], Modification(0, mod.function, mod.direction, mod.weight, "paper"))[0]
    out[:, 2] += floor0 - out[:, 2].min()  # clay rests where it rested (a vertical change about the centroid)
    w = float(mod.weight)
    d = np.asarray(mod.direction, dtype=np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    horizontal = float(np.hypot(d[0], d[1])) > 1e-6
    c = out.mean(0)
    floor = float(out[:, 2].min())

    def scale_xy(f: float, axis: np.ndarray | None = None) -> None:
        if axis is None:
            out[:, :2] = c[:2] + (out[:, :2] - c[:2]) * f
        else:
            t = (out[:, :2] - c[:2]) @ axis
            out[:, :2] += np.outer((f - 1.0) * t, axis)

    if mod.function == "flatten":
        # the clay spreads by the height it loses, counted from what it rests on (support_height)
        ground = support_height(cluster)
        top0, top1 = top_height(cluster) - ground, top_height(out) - ground
        scale_xy(float(np.sqrt(top0 / max(top1, 1e-3 * max(top0, 1e-9)))) if top0 > 0 else 1.0)
    elif mod.function == "thin" or (mod.function == "shorten" and horizontal):
        out[:, 2] = floor + (out[:, 2] - floor) / max(1.0 - SHRINK * w, 1e-3)
    elif mod.function == "shorten":
        scale_xy(1.0 / np.sqrt(max(1.0 - SHRINK * w, 1e-3)))
    elif mod.function == "lengthen" and horizontal:
        u = d[:2] / np.hypot(d[0], d[1])
        scale_xy(1.0 / (1.0 + GROW * w), np.array([-u[1], u[0]]))
    elif mod.function == "lengthen":
        scale_xy(1.0 / np.sqrt(1.0 + GROW * w))
    return out


def support_height(cluster: np.ndarray) -> float:
    """What a perceived cluster (P, 3) rests on, m: the table for a cluster whose lowest point is within
    GROUND_CROP of it (perception crops the table's few millimetres), else its own lowest point."""
    floor = float(np.asarray(cluster)[:, 2].min())
    return 0.0 if floor < GROUND_CROP else floor


def top_height(points: np.ndarray) -> float:
    """A cloud's (P, 3) top, m: its TOP_QUANTILE height (perceived points scatter above the surface)."""
    return float(np.quantile(np.asarray(points)[:, 2], TOP_QUANTILE))


class PieceCounter:
    """Counts the pieces of perceived clay (M, 3): parts linked within LINK_STEPS sampling steps (the
    90th percentile nearest-neighbour distance) of the clay as perceived when the counter is made,
    ignoring parts under MIN_PIECE_SHARE of the points."""

    def __init__(self, clay: np.ndarray):
        from pipeline.geometry.sampling import sampling_step

        pts = np.asarray(clay, np.float64).reshape(-1, 3)
        self.link = max(LINK_STEPS * sampling_step(pts, 0.9), 1e-4)
        self.min_points = max(1, int(round(MIN_PIECE_SHARE * len(pts))))

    def labels(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(labels (M,) of ``points`` (..., 3) flattened: pipeline.geometry.pieces.piece_labels, (n_labels,)
        bool: which labels are pieces, not noise)."""
        from pipeline.geometry.pieces import piece_labels

        labels = piece_labels(np.asarray(points, np.float64).reshape(-1, 3), self.link)
        return labels, np.bincount(labels) >= self.min_points

    def __call__(self, points: np.ndarray) -> int:
        return int(self.labels(points)[1].sum())


def _key(mod: Modification) -> tuple:
    return (mod.indices, mod.function, tuple(round(float(v), 3) for v in mod.direction),
            round(float(mod.weight), 3))


def excluded_keys(exclude=()) -> set:
    """The keys (``_key``) of ``exclude``: modifications, or their dicts (any volume form), not to propose."""
    from pipeline.common.errors import InputError

    keys = set()
    for m in exclude:
        try:
            keys.add(_key(m if isinstance(m, Modification) else Modification.from_dict(m)))
        except (InputError, TypeError, ValueError):  # a refused (invalid) modification: nothing to exclude
            continue
    return keys


def candidates(n_clusters: int, exclude=(), *, volume: str = "kept", groups=()):
    """Every cluster (and every group of clusters in ``groups``: index tuples) x function x direction x
    weight of CANDIDATE_DIRECTIONS and WEIGHTS in the ``volume`` form, less ``exclude`` (modifications, or their
    dicts, that must not be proposed again)."""
    skip = excluded_keys(exclude)
    targets = [*range(n_clusters), *(tuple(g) for g in groups)]
    for c in targets:
        for fn, dirs in CANDIDATE_DIRECTIONS.items():
            for d in dirs:
                for w in WEIGHTS:
                    mod = Modification(cluster=c, function=fn, direction=d, weight=w, volume=volume)
                    if _key(mod) not in skip:
                        yield mod


def greedy_modifications(clusters: np.ndarray, template: np.ndarray, *, max_modifications: int = 3,
                         margin: float = 0.02, min_gain_m: float = 2e-5, exclude=(),
                         topology_weight: float = TOPOLOGY_WEIGHT, step_margin: float | None = None,
                         volume: str = "kept", groups: bool = True) -> SearchResult:
    """Best modifications for clusters (K, L, 3) metres toward the aligned template (T, 3) metres; none of
    ``exclude`` is proposed. ``distances`` are the objective: chamfer (m) raised by ``topology_weight``
    per extra piece (module docstring); 0 leaves pieces out.

    ``step_margin`` None: every chosen modification must gain ``margin`` (relative) on its own. Given: the
    answer's modifications together must gain ``margin`` of the first distance, each at least ``step_margin``
    (relative to the distance before it), so a shape that only changes by several small steps (a stack
    whose every cluster is a little off) is still sculpted.

    ``volume``: the form of the proposed modifications; ``groups``: also propose modifications of the
    clusters' layers, bars and whole shape (pipeline.geometry.groups), in the volume-kept form only."""
    from pipeline.geometry.groups import cluster_groups

    cur = np.asarray(clusters, dtype=np.float64)
    tmpl = np.asarray(template, dtype=np.float64)
    count = PieceCounter(cur) if topology_weight > 0 else None
    target_pieces = PieceCounter(tmpl)(tmpl) if count is not None else 0

    def objective(arr: np.ndarray, cd: float) -> float:
        if count is None:
            return cd
        return cd * (1.0 + topology_weight * max(0, count(arr) - target_pieces))

    d0 = objective(cur, chamfer(cur.reshape(-1, 3), tmpl))
    dists = [d0]
    chosen: list[Modification] = []
    each = margin if step_margin is None else step_margin  # what each modification must gain
    for _ in range(max_modifications):
        best_mod, best_d, best_arr = None, dists[-1], None
        found = [g.indices for g in cluster_groups(cur)] if groups and volume == "kept" else []
        for mod in candidates(len(cur), exclude, volume=volume, groups=found):
            arr = expected_stack(cur, mod)
            cd = chamfer(arr.reshape(-1, 3), tmpl)
            if cd >= best_d - 1e-12:  # the pieces term only raises it: no need to count
                continue
            d = objective(arr, cd)
            if d < best_d - 1e-12:
                best_mod, best_d, best_arr = mod, d, arr
        gain = dists[-1] - best_d
        if best_mod is None or gain < max(each * dists[-1], min_gain_m):
            break
        chosen.append(best_mod)
        dists.append(best_d)
        cur = best_arr
    if step_margin is not None and chosen and dists[0] - dists[-1] < margin * dists[0]:
        return SearchResult(done=True, modifications=[], distances=dists[:1])
    return SearchResult(done=not chosen, modifications=chosen, distances=dists)
