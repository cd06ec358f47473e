"""How the clay's surface reads: bumpiness falls as balls become a smooth body, and a picture's pieces are
its clay regions parted by background pixels."""

import numpy as np
import pytest

from pipeline.geometry.surface import picture_pieces, side_bumpiness, top_bumpiness
from pipeline.world.render import clay_mask
from pipeline.perception.synthetic import balls_particles


def _slab(rng, n, half=(0.0375, 0.0075), height=0.0075):
    return np.c_[rng.uniform(-half[0], half[0], n), rng.uniform(-half[1], half[1], n), rng.uniform(0, height, n)]


def test_a_row_of_balls_is_bumpier_from_above_than_the_slab_of_their_volume():
    rng = np.random.default_rng(0)
    balls = balls_particles([(i, 2, 0) for i in range(5)], 3000, rng)
    slab = _slab(rng, 15000)
    assert top_bumpiness(balls) > 2 * top_bumpiness(slab)
    assert side_bumpiness(balls) > 2 * side_bumpiness(slab)


def test_a_column_of_balls_is_bumpier_from_the_sides_than_a_cylinder():
    rng = np.random.default_rng(1)
    column = balls_particles([(2, 2, k) for k in range(4)], 3000, rng)
    t, r = rng.uniform(0, 2 * np.pi, 12000), 0.0075 * np.sqrt(rng.uniform(0, 1, 12000))
    cylinder = np.c_[r * np.cos(t), r * np.sin(t), rng.uniform(0, 0.06, 12000)]
    assert side_bumpiness(column) > 1.2 * side_bumpiness(cylinder)


def test_bumpiness_is_in_metres_and_does_not_depend_on_where_the_clay_stands():
    rng = np.random.default_rng(2)
    balls = balls_particles([(i, 2, 0) for i in range(3)], 2000, rng)
    b = top_bumpiness(balls)
    assert 1e-4 < b < 1e-2
    assert top_bumpiness(balls + [0.01, -0.005, 0.0]) == pytest.approx(b, rel=0.15)


def test_picture_pieces_count_clay_regions_parted_by_background():
    img = np.full((64, 64, 3), 230, np.uint8)
    clay = np.array([190, 100, 70], np.uint8)
    img[10:30, 10:30] = clay
    img[10:30, 31:50] = clay  # one background column between them: two pieces
    assert picture_pieces(clay_mask(img)) == 2
    img[20, 30] = clay  # a bridge of clay pixels joins them
    assert picture_pieces(clay_mask(img)) == 1
    img[60, 60] = clay  # a speck under the share that counts
    assert picture_pieces(clay_mask(img)) == 1
    assert picture_pieces(np.zeros((8, 8), bool)) == 0
