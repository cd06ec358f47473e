"""Geometric sub-goal search (the rule-based reasoner's answer to the sub-goal role).

Greedy: with the template aligned to the clay, try every cluster x function x direction x weight in
CANDIDATES on the (K, L, 3) clusters, keep the one that lowers the chamfer distance clay-to-template
most, apply it, repeat up to ``max_modifications`` times. It stops ('done') when the best candidate
improves the distance by less than ``margin`` (relative) or less than ``min_gain_m`` (metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.distances import chamfer
from pipeline.geometry.modify import Modification, apply_modification

AXES = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
DIAGONALS = ((0.7071067811865476, 0.7071067811865476, 0.0), (0.7071067811865476, -0.7071067811865476, 0.0))
CANDIDATE_DIRECTIONS = {
    "lengthen": AXES,
    "shorten": AXES,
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
                         margin: float = 0.005, min_gain_m: float = 2e-5, exclude=()) -> SearchResult:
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
            arr = apply_modification(cur, mod)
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
