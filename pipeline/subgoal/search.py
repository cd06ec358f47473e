"""Geometric sub-goal search (the rule-based reasoner's answer to the sub-goal role).

Greedy: with the template aligned to the clay, try every cluster x function x direction x weight in
CANDIDATES on the (K, L, 3) clusters, keep the one that lowers the chamfer distance clay-to-template
most, apply it, repeat up to ``max_modifications`` times. It stops ('done') when the best candidate
improves the distance by less than ``margin`` (relative) or less than ``min_gain_m`` (metres).

Each candidate is scored by what the robot's action would make of the cluster, ``expected_effect``:
the modification with the clay's volume kept (a press spreads what it lowers, a squeeze raises what
it narrows), where the paper's functions move points along one axis only. The answer is the paper's
modification itself; only the choice among them knows that clay is incompressible.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass
class SearchResult:
    """modifications: chosen in order; distances: chamfer (m) before and after each one."""

    done: bool
    modifications: list[Modification]
    distances: list[float]


def expected_effect(cluster: np.ndarray, mod: Modification) -> np.ndarray:
    """The cluster (P, 3) after ``mod`` as clay would take it: the paper's modification, then the axes it
    leaves alone scaled so that the volume stays (offsets from the centroid; heights above the cluster's
    floor). flatten by h1/h0: x-y by sqrt(h0/h1); thin by s across a direction: heights by 1/s; shorten
    by s along a horizontal u: heights by 1/s, along z: x-y by 1/sqrt(s); lengthen by g along a
    horizontal u: the horizontal perpendicular by 1/g, along z: x-y by 1/sqrt(g). The cluster keeps
    resting on its floor."""
    from pipeline.geometry.modify import GROW, SHRINK

    floor0 = float(np.asarray(cluster)[:, 2].min())
    out = apply_modification(cluster[None], Modification(0, mod.function, mod.direction, mod.weight))[0]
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
        scale_xy(1.0 / np.sqrt(max(1.0 - SHRINK * w, 1e-3)))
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


def _key(mod: Modification) -> tuple:
    return (int(mod.cluster), mod.function, tuple(round(float(v), 3) for v in mod.direction), round(float(mod.weight), 3))


def candidates(n_clusters: int, exclude=()):
    """Every cluster x function x direction x weight of CANDIDATE_DIRECTIONS and WEIGHTS, less ``exclude``
    (modifications, or their dicts, that must not be proposed again)."""
    skip = {_key(m if isinstance(m, Modification) else Modification.from_dict(m)) for m in exclude}
    for c in range(n_clusters):
        for fn, dirs in CANDIDATE_DIRECTIONS.items():
            for d in dirs:
                for w in WEIGHTS:
                    mod = Modification(cluster=c, function=fn, direction=d, weight=w)
                    if _key(mod) not in skip:
                        yield mod


def greedy_modifications(clusters: np.ndarray, template: np.ndarray, *, max_modifications: int = 3,
                         margin: float = 0.02, min_gain_m: float = 2e-5, exclude=()) -> SearchResult:
    """Best modifications for clusters (K, L, 3) metres toward the aligned template (T, 3) metres; none of
    ``exclude`` is proposed."""
    cur = np.asarray(clusters, dtype=np.float64)
    tmpl = np.asarray(template, dtype=np.float64)
    d0 = chamfer(cur.reshape(-1, 3), tmpl)
    dists = [d0]
    chosen: list[Modification] = []
    for _ in range(max_modifications):
        best_mod, best_d, best_arr = None, dists[-1], None
        for mod in candidates(len(cur), exclude):
            arr = cur.copy()
            arr[mod.cluster] = expected_effect(cur[mod.cluster], mod)
            d = chamfer(arr.reshape(-1, 3), tmpl)
            if d < best_d - 1e-12:
                best_mod, best_d, best_arr = mod, d, arr
        gain = dists[-1] - best_d
        if best_mod is None or gain < max(margin * dists[-1], min_gain_m):
            break
        chosen.append(best_mod)
        dists.append(best_d)
        cur = best_arr
    return SearchResult(done=not chosen, modifications=chosen, distances=dists)
