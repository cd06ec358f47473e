"""Shape distances (pipeline.geometry.distances) against brute force and independent references."""

from __future__ import annotations

import numpy as np
import ot
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist, directed_hausdorff

from pipeline.geometry import distances as D

SIZES = [(1, 1), (5, 9), (64, 64), (200, 137), (256, 256)]


def _clouds(rng, n, m, scale=0.02):
    return rng.normal(size=(n, 3)) * scale, rng.normal(size=(m, 3)) * scale + 0.003


@pytest.mark.parametrize("n,m", SIZES)
def test_chamfer_distance_matches_bruteforce(rng, n, m):
    a, b = _clouds(rng, n, m)
    for squared in (False, True):
        assert D.chamfer(a, b, squared=squared) == pytest.approx(D.chamfer_reference(a, b, squared=squared), abs=1e-12)
    # independent reference: scipy cdist
    c = cdist(a, b)
    assert D.chamfer(a, b) == pytest.approx(c.min(1).mean() + c.min(0).mean(), abs=1e-9)


def test_chamfer_distance_properties(rng):
    a, b = _clouds(rng, 100, 80)
    assert D.chamfer(a, a) == 0.0
    assert D.chamfer(a, b) == pytest.approx(D.chamfer(b, a), abs=1e-15)
    shift = np.array([0.01, 0.0, 0.0])
    # a far translate: every nearest neighbour is the translate itself -> CD = 2 * |shift|
    single = np.zeros((1, 3))
    assert D.chamfer(single, single + shift) == pytest.approx(0.02)


@pytest.mark.parametrize("n,m", SIZES)
def test_hausdorff_distance_matches_scipy_directed_hausdorff(rng, n, m):
    a, b = _clouds(rng, n, m)
    expected = max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])
    c = cdist(a, b)
    independent = max(c.min(1).max(), c.min(0).max())
    assert expected == pytest.approx(independent, abs=1e-12)
    for fn in (D.hausdorff, D.hausdorff_kdtree, D.hausdorff_reference):
        assert fn(a, b) == pytest.approx(independent, abs=1e-6)


@pytest.mark.parametrize("n", [1, 7, 64, 256])
def test_emd_exact_matches_assignment_and_pot(rng, n):
    a, b = _clouds(rng, n, n)
    cost = cdist(a, b)
    r, c = linear_sum_assignment(cost)
    lsa = cost[r, c].mean()
    pot = ot.emd2(np.full(n, 1 / n), np.full(n, 1 / n), cost)
    assert D.emd(a, b) == pytest.approx(lsa, abs=1e-6)
    assert D.emd(a, b) == pytest.approx(pot, abs=1e-6)
    assert D.emd_reference(a, b) == pytest.approx(pot, abs=1e-6)
    value, perm = D.emd_assignment(a, b)
    assert sorted(perm.tolist()) == list(range(n))
    assert np.linalg.norm(a - b[perm], axis=1).mean() == pytest.approx(value, abs=1e-12)


def test_emd_distance_bounds_and_identity(rng):
    a, b = _clouds(rng, 128, 128)
    assert D.emd(a, a) == pytest.approx(0.0, abs=1e-15)
    assert D.emd(a, b[rng.permutation(128)]) == pytest.approx(D.emd(a, b), abs=1e-12)
    # EMD of a translated copy is exactly the translation length; it is never below the Chamfer halves
    t = np.array([0.0, 0.004, 0.0])
    assert D.emd(a, a + t) <= 0.004 + 1e-12
    c = cdist(a, b)
    assert D.emd(a, b) >= max(c.min(1).mean(), c.min(0).mean()) - 1e-12


@pytest.mark.parametrize("n,m,scale", [(100, 130, 0.01), (90, 60, 0.02),
                                       pytest.param(256, 300, 0.03, marks=pytest.mark.slow)])
def test_emd_sinkhorn_error_against_pot(rng, n, m, scale):
    """The documented error: never below the exact EMD, above it by under 1% on clay-sized clouds."""
    a, b = _clouds(rng, n, m, scale)
    exact = ot.emd2(np.full(n, 1 / n), np.full(m, 1 / m), cdist(a, b))
    approx = D.emd(a, b)  # unequal sizes -> Sinkhorn
    assert approx >= exact - 1e-7
    assert approx - exact <= 0.01 * exact
    assert D.emd(a, b, method="sinkhorn") == approx


def test_emd_sinkhorn_on_equal_sizes_close_to_exact(rng):
    a, b = _clouds(rng, 120, 120, 0.01)
    exact = D.emd(a, b, method="exact")
    assert exact - 1e-7 <= D.emd(a, b, method="sinkhorn") <= 1.01 * exact


@pytest.mark.parametrize("voxel", [0.002, 0.005, 0.01])
def test_voxel_iou_distance_matches_reference(rng, voxel):
    a, b = _clouds(rng, 300, 250)
    assert D.voxel_iou(a, b, voxel) == pytest.approx(D.voxel_iou_reference(a, b, voxel), abs=1e-12)
    assert D.voxel_iou(a, a, voxel) == 1.0
    assert D.voxel_iou(a, a + 1.0, voxel) == 0.0


def test_distance_bad_shapes_raise_valueerror_naming_the_shape(rng):
    good = rng.normal(size=(10, 3))
    for fn in (D.chamfer, D.hausdorff, D.emd):
        with pytest.raises(ValueError, match=r"\(P, 3\)"):
            fn(good, rng.normal(size=(10, 2)))
        with pytest.raises(ValueError, match="at least 1"):
            fn(np.zeros((0, 3)), good)
    with pytest.raises(ValueError, match="equal sizes"):
        D.emd(good, good[:5], method="exact")
    with pytest.raises(ValueError, match="method"):
        D.emd(good, good, method="fast")
    with pytest.raises(ValueError, match="voxel"):
        D.voxel_iou(good, good, voxel=0.0)
