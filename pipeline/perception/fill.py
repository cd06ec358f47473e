"""The clay's solid from what the cameras see of it: a perceived surface cloud -> points filling its volume.

Cameras see the clay's top and sides, never the face on the table nor its inside. Where a model of the
clay is needed (the pipeline's effect model, pipeline.subgoal.effect_model), the solid is rebuilt from
the perceived points and the clay's known volume (the robot knows how much clay it placed):

1. the perceived points are marked on a voxel lattice (``voxel`` metres) over their bounding box and
   dilated by ``close_voxels`` (closing the gaps between camera samples, so the shell is watertight);
2. the table closes the bottom (a solid layer under z = 0), and every voxel the outside cannot reach
   through the shell is inside (scipy.ndimage.binary_fill_holes): the shell with its inside;
3. the dilated solid is larger than the clay by the dilation: it is shrunk from its outer surface (not
   from the table) by the depth at which its volume equals the clay's (``volume``), by the Euclidean
   distance of each voxel to the outside;
4. ``n`` points are drawn uniformly in the kept voxels (seeded).

Where the filled solid holds less than MIN_FILLED of the clay's volume (too little of the clay seen),
``solid_points`` returns None with the share it found, and the caller goes on without a model. A shell
with a hole wider than the dilation is not filled inside: it is kept as a thick shell (the dilation), so
the model's clay is hollow there; the perceived clouds of the paper's shapes at `ci` filled to 1.8-3.4
times the clay's volume before shrinking (closed shells).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VOXEL = 0.0015  # m
CLOSE_VOXELS = 3  # dilation of the perceived points, voxels (4.5 mm at 1.5 mm: the cameras' sampling gaps and the table band perception crops)
MIN_FILLED = 0.8  # the filled solid must hold at least this share of the clay's volume


@dataclass
class Solid:
    """points (n, 3) float32 metres, uniform in the rebuilt solid; filled_share: the filled volume (before
    shrinking) over the clay's; depth_m: how far the solid was shrunk from its outer surface."""

    points: np.ndarray
    filled_share: float
    depth_m: float


def _ball(r: int) -> np.ndarray:
    ax = np.arange(-r, r + 1)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    return (X * X + Y * Y + Z * Z) <= r * r + 1e-9


def solid_points(surface: np.ndarray, volume: float, n: int, rng: np.random.Generator, *,
                 voxel: float = VOXEL, close_voxels: int = CLOSE_VOXELS) -> tuple[Solid | None, float]:
    """``n`` points filling the solid that the perceived ``surface`` points (M, 3) m bound, with the clay's
    ``volume`` m^3 (module docstring), and the filled share of that volume; (None, share) when the shell
    holds less than MIN_FILLED of it."""
    from scipy import ndimage

    pts = np.asarray(surface, np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(1) & (pts[:, 2] >= 0.0)]
    if len(pts) == 0 or volume <= 0 or n <= 0:
        return None, 0.0
    pad = close_voxels + 2
    lo = pts.min(0) - pad * voxel
    lo[2] = -voxel  # one layer under the table: the table closes the bottom
    idx = np.floor((pts - lo) / voxel).astype(int)
    shape = idx.max(0) + pad + 1
    occ = np.zeros(shape, bool)
    occ[tuple(idx.T)] = True
    occ[:, :, 0] = True
    shell = ndimage.binary_dilation(occ, structure=_ball(close_voxels))
    shell[:, :, 0] = True
    filled = ndimage.binary_fill_holes(shell)
    filled[:, :, 0] = False
    cell = voxel ** 3
    share = float(filled.sum() * cell / volume)
    if share < MIN_FILLED:
        return None, share
    # depth below the outer surface; the table is not an outer surface (the layer under it counts as solid)
    solid_for_depth = filled.copy()
    solid_for_depth[:, :, 0] = True
    depth = ndimage.distance_transform_edt(solid_for_depth)
    depth[:, :, 0] = 0.0
    want = int(round(volume / cell))
    inside = depth[filled]
    if want < len(inside):
        cut = float(np.sort(inside)[::-1][want - 1])
        keep = filled & (depth >= cut)
    else:
        cut, keep = 0.0, filled
    cells = np.argwhere(keep)
    pick = cells[rng.integers(0, len(cells), size=n)]
    out = lo + (pick + rng.random((n, 3))) * voxel
    out[:, 2] = np.maximum(out[:, 2], 0.0)
    return Solid(out.astype(np.float32), share, max(0.0, (cut - 1.0) * voxel)), share
