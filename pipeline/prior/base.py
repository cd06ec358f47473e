"""What every text-to-shape prior returns, and the voxelisation onto the 5 x 5 x 5 placement grid."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pipeline.world.base import CELL_SIZE, GRID_CELLS


STRAY_SHARE = 0.3  # a connected part smaller than this share of the shape's largest part is a stray


@dataclass
class PriorResult:
    """A shape guess for a prompt.

    cloud: (N, 3) float32, metres, world frame (table z = 0, centred on x = y = 0), fits the grid.
    occupancy: (5, 5, 5) bool indexed [i, j, k]. name: the template or model that made it.
    params: the shape parameters used. score: match confidence in [0, 1] (1 for an exact name).
    solid: where the prior knows its shape as a solid (a template's mask), (M, 3) metres -> (M,) bool
    inside; None for a cloud-only prior (the smooth goal then fills the cloud, pipeline.prior.goal).
    """

    cloud: np.ndarray
    occupancy: np.ndarray
    name: str
    params: dict = field(default_factory=dict)
    score: float = 1.0
    backend: str = "templates"
    solid: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False, compare=False)

    def cells(self) -> list[list[int]]:
        """Occupied cells [[i, j, k], ...] sorted bottom-up (k, then i, then j)."""
        idx = np.argwhere(self.occupancy)
        order = np.lexsort((idx[:, 1], idx[:, 0], idx[:, 2]))
        return [[int(v) for v in idx[n]] for n in order]

    def body_cells(self, min_share: float = STRAY_SHARE) -> list[list[int]]:
        """The occupied cells less strays, in ``cells()`` order: a stray is a cell of a connected part
        (cells touching by a face, edge or corner) smaller than ``min_share`` of the largest part, as
        a noisy cloud prior (Point-E) leaves around its shape. A template has none."""
        from scipy import ndimage

        labels, n = ndimage.label(self.occupancy, structure=np.ones((3, 3, 3), dtype=bool))
        if n <= 1:
            return self.cells()
        sizes = np.bincount(labels.ravel())[1:]
        keep = {i + 1 for i, s in enumerate(sizes) if s >= min_share * sizes.max()}
        return [c for c in self.cells() if labels[tuple(c)] in keep]

    def describe(self) -> dict:
        """JSON summary for plan.json's "prior" field."""
        return {"name": self.name, "params": dict(self.params), "cells": self.cells(), "backend": self.backend,
                "score": round(float(self.score), 4)}


def grid_to_metres(g: np.ndarray) -> np.ndarray:
    """(N, 3) continuous grid coordinates (cell i spans [i, i+1]) -> (N, 3) float32 metres."""
    g = np.asarray(g, dtype=np.float64)
    half = GRID_CELLS / 2
    out = np.empty_like(g)
    out[:, 0] = (g[:, 0] - half) * CELL_SIZE
    out[:, 1] = (g[:, 1] - half) * CELL_SIZE
    out[:, 2] = g[:, 2] * CELL_SIZE
    return out.astype(np.float32)


def metres_to_grid(p: np.ndarray) -> np.ndarray:
    """(N, 3) metres -> (N, 3) continuous grid coordinates; inverse of grid_to_metres."""
    p = np.asarray(p, dtype=np.float64)
    half = GRID_CELLS / 2
    return np.stack([p[:, 0] / CELL_SIZE + half, p[:, 1] / CELL_SIZE + half, p[:, 2] / CELL_SIZE], axis=1)


def voxelize(cloud: np.ndarray, min_fraction: float = 0.3) -> np.ndarray:
    """(N, 3) metres -> (5, 5, 5) bool: a cell is occupied when it holds at least ``min_fraction`` of
    the points of the fullest cell (points outside the grid are ignored)."""
    g = np.floor(metres_to_grid(cloud)).astype(int)
    inside = np.all((g >= 0) & (g < GRID_CELLS), axis=1)
    counts = np.zeros((GRID_CELLS,) * 3, dtype=np.int64)
    np.add.at(counts, tuple(g[inside].T), 1)
    if counts.max() == 0:
        return counts.astype(bool)
    return counts >= max(1, min_fraction * counts.max())


def fit_to_grid(cloud: np.ndarray, margin: float = 0.98) -> np.ndarray:
    """Scale and move an arbitrary (N, 3) cloud (z up) so it rests on the table, centred, inside the grid.

    Keeps the aspect ratio; the largest extent becomes ``margin`` of the 7.5 cm workspace.
    """
    c = np.asarray(cloud, dtype=np.float64)
    lo, hi = c.min(axis=0), c.max(axis=0)
    ext = float(np.max(hi - lo)) or 1.0
    scale = margin * GRID_CELLS * CELL_SIZE / ext
    out = (c - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])) * scale
    return out.astype(np.float32)
