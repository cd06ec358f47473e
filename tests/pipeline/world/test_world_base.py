"""The grid, the grasp and its normalisation (DESIGN.md units and frames)."""

import math

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world.base import (Grasp, cell_center, check_cell, denormalize_actions, normalize_actions,
                                 normalize_positions)


def test_cell_centres_follow_design():
    np.testing.assert_allclose(cell_center((2, 2, 0)), [0, 0, 0.0075])
    np.testing.assert_allclose(cell_center((0, 4, 4)), [-0.03, 0.03, 0.0675])


@pytest.mark.parametrize("cell", [(5, 0, 0), (0, -1, 0), (0, 0, 7), (1.5, 0, 0), "abc"])
def test_bad_cells_are_refused(cell):
    with pytest.raises(InputError):
        check_cell(cell)


def test_normalisation_roundtrip(rng):
    a = np.stack([rng.uniform(-0.06, 0.06, 50), rng.uniform(-0.06, 0.06, 50), rng.uniform(0, 0.08, 50),
                  rng.uniform(-math.pi / 2, math.pi / 2, 50), rng.uniform(0.005, 0.05, 50)], 1)
    n = normalize_actions(a)
    assert n.min() >= -1 and n.max() <= 1
    np.testing.assert_allclose(denormalize_actions(n), a, atol=1e-6)
    np.testing.assert_array_equal(normalize_positions(a[:, :3]), n[:, :3])  # points in the grasp's x, y, z units


def test_grasp_validation_names_field():
    with pytest.raises(InputError, match="'d'"):
        Grasp(0, 0, 0.01, 0, 0.2).validate()
    with pytest.raises(InputError, match="'rz'"):
        Grasp(0, 0, 0.01, math.pi / 2, 0.02).validate()
    Grasp(0, 0, 0.01, 0.3, 0.02).validate()
