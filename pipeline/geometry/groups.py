"""Groups of clusters a sub-goal can modify as one body (DESIGN.md "Sub-goals"): the layers of a stack, the
bars (rows) within a layer, and the whole shape.

A layer is the clusters whose centroids lie within LAYER_TOLERANCE of each other in z (clusters are ordered
by centroid z, so a layer is a run of consecutive indices); a bar is the clusters of one layer whose
centroids lie on one line along x, y or a diagonal (within BAR_TOLERANCE of it, at least BAR_MIN of them);
the whole shape is every cluster. Only groups of two or more clusters are listed, and no group twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._checks import as_clusters

LAYER_TOLERANCE = 0.006  # m: centroids this close in z are one layer (a cell is 15 mm)
BAR_TOLERANCE = 0.004  # m: centroids this close to a line are on it
BAR_MIN = 2  # a bar holds at least this many clusters
BAR_DIRECTIONS = {"x": (1.0, 0.0), "y": (0.0, 1.0), "diagonal x=y": (math.sqrt(0.5), math.sqrt(0.5)),
                  "diagonal x=-y": (math.sqrt(0.5), -math.sqrt(0.5))}


@dataclass(frozen=True)
class ClusterGroup:
    """``kind``: 'layer', 'bar' or 'whole'; ``indices``: the clusters, ascending; ``axis``: a bar's x-y
    direction (unit), else None; ``label``: how the prompt names it."""

    kind: str
    indices: tuple[int, ...]
    label: str
    axis: tuple[float, float] | None = None


def _runs(values: np.ndarray, tolerance: float) -> list[list[int]]:
    """Indices of ``values`` grouped into runs of sorted values no more than ``tolerance`` apart."""
    order = np.argsort(values, kind="stable")
    runs: list[list[int]] = []
    for i in order:
        if runs and values[i] - values[runs[-1][-1]] <= tolerance:
            runs[-1].append(int(i))
        else:
            runs.append([int(i)])
    return runs


def cluster_groups(clusters, *, layers: bool = True, bars: bool = True, whole: bool = True) -> list[ClusterGroup]:
    """The layers, bars and whole shape of ``clusters`` (K, P, 3) m (module docstring), layers bottom first."""
    arr = np.asarray(as_clusters(clusters), np.float64)
    cent = arr.mean(axis=1)
    out: list[ClusterGroup] = []
    seen: set[tuple[int, ...]] = set()

    def add(group: ClusterGroup) -> None:
        if len(group.indices) >= 2 and group.indices not in seen:
            seen.add(group.indices)
            out.append(group)

    layer_runs = _runs(cent[:, 2], LAYER_TOLERANCE)
    for run in layer_runs:
        idx = tuple(sorted(run))
        z = cent[list(idx), 2]
        if layers and len(idx) < len(arr):
            add(ClusterGroup("layer", idx, f"layer at z {z.min() * 1000:.0f}-{z.max() * 1000:.0f} mm"))
        if not bars or len(idx) < BAR_MIN:
            continue
        for name, (ux, uy) in BAR_DIRECTIONS.items():
            across = cent[list(idx), 0] * -uy + cent[list(idx), 1] * ux
            for line in _runs(across, BAR_TOLERANCE):
                members = tuple(sorted(idx[i] for i in line))
                if BAR_MIN <= len(members) < len(arr):  # a bar as long as its layer is the layer (dropped by add)
                    add(ClusterGroup("bar", members, f"bar along {name}", (ux, uy)))
    if whole:
        add(ClusterGroup("whole", tuple(range(len(arr))), "the whole shape"))
    return out


def describe_groups(clusters) -> str:
    """One line per group of ``clusters`` (K, L, 3) for the sub-goal prompt: its clusters and what it is."""
    groups = cluster_groups(clusters)
    if not groups:
        return ""
    lines = [f"- {list(g.indices)}: {g.label}" for g in groups]
    return "GROUPS of clusters you may modify as one body:\n" + "\n".join(lines) + "\n"
