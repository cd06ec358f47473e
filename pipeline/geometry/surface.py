"""How the clay's surface reads to a viewer: bumpiness (do the balls still show?) and pieces in a picture.

Bumpiness (mm) is a map's deviation from its own smoothed self. The map is the clay's height map seen
from above (``top_bumpiness``: the highest point per BIN x BIN column), or its depth maps seen from the
four sides (``side_bumpiness``: the nearest point per BIN x BIN pixel of the vertical plane, the mean
over the four views). Bins are at least 1.5 particle spacings wide (the particles' own gaps are no bump),
and pixels with no point but clay on both sides are filled (a morphological closing). The smoothed map
is a Gaussian of SMOOTH_SIGMA normalised over the clay's pixels, so the clay's outline is not smoothed
into the table; the deviation is the root mean square of map minus smoothed map over the clay's
pixels at least EDGE inside its outline (a ball's rim falls as steeply as a smooth shape's edge; what
differs is the domes and the valleys between them). Placed balls of 15 mm read a few millimetres; a
smooth slab under one.

Pieces in a picture (``picture_pieces``): connected regions (4-connected: background pixels between
lumps are a gap) of the pixels that read as clay (the mask pipeline.world.render.clay_mask makes of the
picture), counting regions of at least MIN_PIECE_SHARE of the clay's pixels.
"""

from __future__ import annotations

import numpy as np

from ._checks import as_cloud

SMOOTH_SIGMA = 0.004  # m: the Gaussian the map is compared with (ball-scale bumps: 15 mm balls)
EDGE = 0.003  # m: pixels nearer the outline than this are left out of the deviation
MIN_BIN = 0.001  # m: the map's pixel, at least
SPACING_BINS = 1.5  # ... and at least this many particle spacings
MIN_PIECE_SHARE = 0.005  # a region of the picture is a piece when it holds this share of the clay's pixels


def _bin(points: np.ndarray, spacing: float | None) -> float:
    from .sampling import sampling_step

    step = spacing if spacing is not None else sampling_step(points, 0.5)
    return max(MIN_BIN, SPACING_BINS * float(step))


def _map(u: np.ndarray, v: np.ndarray, value: np.ndarray, bin_m: float, nearest_is_max: bool
         ) -> tuple[np.ndarray, np.ndarray]:
    """(map, mask) over the (u, v) bins of the points: the highest (or lowest) ``value`` per bin, holes closed."""
    from scipy import ndimage

    iu = np.floor((u - u.min()) / bin_m).astype(int) + 2
    iv = np.floor((v - v.min()) / bin_m).astype(int) + 2
    shape = (iu.max() + 3, iv.max() + 3)
    fill = -np.inf if nearest_is_max else np.inf
    m = np.full(shape, fill)
    if nearest_is_max:
        np.maximum.at(m, (iu, iv), value)
    else:
        np.minimum.at(m, (iu, iv), value)
    mask = np.isfinite(m)
    closed = ndimage.binary_closing(mask, structure=np.ones((3, 3), bool))
    holes = closed & ~mask
    if holes.any():  # a pixel the points missed: the mean of its neighbours that hold clay
        vals = np.where(mask, m, 0.0)
        num = ndimage.uniform_filter(vals, 3, mode="constant")
        den = ndimage.uniform_filter(mask.astype(float), 3, mode="constant")
        m[holes] = num[holes] / np.maximum(den[holes], 1e-12)
    return np.where(closed, m, 0.0), closed


def map_bumpiness(values: np.ndarray, mask: np.ndarray, bin_m: float) -> float:
    """RMS (m) of a map (H, W) minus its Gaussian (SMOOTH_SIGMA) normalised over ``mask``, over the mask's
    pixels at least EDGE inside it (all of the mask where nothing is that far inside); 0 for an empty mask."""
    from scipy import ndimage

    if not mask.any():
        return 0.0
    sigma = SMOOTH_SIGMA / bin_m
    w = mask.astype(float)
    smooth = ndimage.gaussian_filter(values * w, sigma, mode="constant") / np.maximum(
        ndimage.gaussian_filter(w, sigma, mode="constant"), 1e-12)
    inner = ndimage.binary_erosion(mask, iterations=max(1, int(round(EDGE / bin_m))))
    keep = inner if inner.any() else mask
    return float(np.sqrt(np.mean((values - smooth)[keep] ** 2)))


def top_bumpiness(points, spacing: float | None = None) -> float:
    """Bumpiness (m) of the clay's (N, 3) height map seen from above (module docstring). ``spacing``: the
    particles' spacing, m (default: measured from the points)."""
    p = as_cloud(points, "points")
    b = _bin(p, spacing)
    values, mask = _map(p[:, 0], p[:, 1], p[:, 2], b, nearest_is_max=True)
    return map_bumpiness(values, mask, b)


def side_bumpiness(points, spacing: float | None = None) -> float:
    """Bumpiness (m) of the clay's (N, 3) depth maps seen from the four sides (+x, -x, +y, -y), their mean."""
    p = as_cloud(points, "points")
    b = _bin(p, spacing)
    out = []
    for axis, across in ((0, 1), (1, 0)):
        for nearest_is_max in (True, False):  # seen from + and from -: the largest or smallest coordinate
            values, mask = _map(p[:, across], p[:, 2], p[:, axis], b, nearest_is_max)
            out.append(map_bumpiness(values, mask, b))
    return float(np.mean(out))


def picture_pieces(mask: np.ndarray, min_share: float = MIN_PIECE_SHARE) -> int:
    """Pieces of clay in a picture, given as its (H, W) bool mask of the pixels that read as clay
    (pipeline.world.render.clay_mask of the image) (module docstring)."""
    from scipy import ndimage

    mask = np.asarray(mask, bool)
    if not mask.any():
        return 0
    labels, n = ndimage.label(mask)  # 4-connected: a background pixel between two lumps parts them
    sizes = np.bincount(labels.ravel())[1:]
    return int((sizes >= min_share * mask.sum()).sum())
