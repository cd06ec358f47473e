"""The clay's solid rebuilt from its perceived surface (pipeline.perception.fill)."""

from __future__ import annotations

import math

import numpy as np

from pipeline.geometry.distances import chamfer
from pipeline.perception.fill import solid_points


def _box_surface(rng, half=(0.015, 0.01), height=0.02, n=6000) -> np.ndarray:
    """What cameras see of a box on the table: its top and four sides, never the face on the table."""
    hx, hy = half
    top = np.column_stack([rng.uniform(-hx, hx, n), rng.uniform(-hy, hy, n), np.full(n, height)])
    sx = np.column_stack([rng.choice([-hx, hx], n), rng.uniform(-hy, hy, n), rng.uniform(0, height, n)])
    sy = np.column_stack([rng.uniform(-hx, hx, n), rng.choice([-hy, hy], n), rng.uniform(0, height, n)])
    return np.concatenate([top, sx, sy]) + rng.normal(0, 0.0003, (3 * n, 3))


def _box_solid(rng, half=(0.015, 0.01), height=0.02, n=4000) -> np.ndarray:
    return np.column_stack([rng.uniform(-half[0], half[0], n), rng.uniform(-half[1], half[1], n),
                            rng.uniform(0, height, n)])


def test_a_box_seen_from_above_and_the_sides_is_filled_with_its_volume():
    rng = np.random.default_rng(0)
    volume = 0.03 * 0.02 * 0.02
    solid, share = solid_points(_box_surface(rng), volume, 3000, np.random.default_rng(1))
    assert solid is not None and solid.points.shape == (3000, 3) and solid.points.dtype == np.float32
    assert share > 1.0  # the dilated shell with its inside holds more than the clay: it is shrunk to it
    p = solid.points.astype(np.float64)
    assert p[:, 2].min() >= 0.0  # nothing under the table
    truth = _box_solid(rng)
    # filled, not a shell: the middle of the box holds points, and the cloud matches the solid box
    assert (np.linalg.norm(p - [0, 0, 0.01], axis=1) < 0.004).sum() > 20
    assert chamfer(p, truth) < 0.0025
    # shrunk to the volume: the cloud spans the box, not the box grown by the dilation
    assert np.all(np.abs(p[:, 0]) < 0.015 + 0.0025) and p[:, 2].max() < 0.02 + 0.0025


def test_too_little_seen_for_the_clay_s_volume_fills_nothing_and_says_how_much_it_held():
    rng = np.random.default_rng(0)
    surface = _box_surface(rng, half=(0.02, 0.02), height=0.02)
    corner = surface[(surface[:, 0] > 0.015) & (surface[:, 1] > 0.015)]  # one corner of the clay seen
    solid, share = solid_points(corner, 0.04 * 0.04 * 0.02, 1000, np.random.default_rng(1))
    assert solid is None and 0.0 < share < 0.8


def test_the_fill_is_seeded():
    rng = np.random.default_rng(3)
    surface = _box_surface(rng)
    a, _ = solid_points(surface, 1.2e-5, 500, np.random.default_rng(7))
    b, _ = solid_points(surface, 1.2e-5, 500, np.random.default_rng(7))
    assert np.array_equal(a.points, b.points)


def test_no_points_or_no_volume_is_no_solid():
    assert solid_points(np.zeros((0, 3)), 1e-5, 10, np.random.default_rng(0)) == (None, 0.0)
    assert solid_points(np.ones((5, 3)) * 0.01, 0.0, 10, np.random.default_rng(0)) == (None, 0.0)
    assert not math.isnan(solid_points(np.ones((5, 3)) * 0.01, 1e-5, 10, np.random.default_rng(0))[1])
