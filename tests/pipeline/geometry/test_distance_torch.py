"""Batched torch distances equal the numpy ones and are differentiable."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.geometry import distances as D
from pipeline.geometry.distances_torch import chamfer_torch, emd_torch, hausdorff_torch


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """One intra-op thread: on the shared 2-core machine two threads contend and run ~10x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _batch(rng, b, n, m, scale=0.01):
    return rng.normal(size=(b, n, 3)) * scale, rng.normal(size=(b, m, 3)) * scale + 0.002


@pytest.mark.parametrize("n,m", [(1, 1), (17, 33), (256, 256)])
def test_chamfer_and_hausdorff_distance_torch_equal_numpy(rng, n, m):
    a, b = _batch(rng, 3, n, m)
    ta, tb = torch.tensor(a), torch.tensor(b)
    cd = chamfer_torch(ta, tb).numpy()
    cd2 = chamfer_torch(ta, tb, squared=True).numpy()
    hd = hausdorff_torch(ta, tb).numpy()
    assert cd.shape == (3,)
    for i in range(3):
        assert cd[i] == pytest.approx(D.chamfer(a[i], b[i]), abs=1e-9)
        assert cd2[i] == pytest.approx(D.chamfer(a[i], b[i], squared=True), abs=1e-12)
        assert hd[i] == pytest.approx(D.hausdorff(a[i], b[i]), abs=1e-9)


def test_emd_torch_exact_equals_numpy_and_sinkhorn_within_two_percent(rng):
    a, b = _batch(rng, 3, 256, 256)
    ta, tb = torch.tensor(a), torch.tensor(b)
    ref = np.array([D.emd(x, y) for x, y in zip(a, b)])
    np.testing.assert_allclose(emd_torch(ta, tb, method="exact").numpy(), ref, atol=1e-9)
    approx = emd_torch(ta, tb).numpy()
    assert np.all(np.abs(approx / ref - 1) < 0.02)
    # float32 input stays float32 and close
    a32 = emd_torch(ta.float(), tb.float())
    assert a32.dtype == torch.float32
    np.testing.assert_allclose(a32.numpy(), approx, rtol=1e-3)


def test_distance_torch_gradients_are_finite_and_reduce_the_distance(rng):
    a, b = _batch(rng, 2, 64, 64)
    ta = torch.tensor(a, requires_grad=True)
    tb = torch.tensor(b)
    for fn in (chamfer_torch, emd_torch):
        if ta.grad is not None:
            ta.grad = None
        loss = fn(ta, tb).sum()
        loss.backward()
        g = ta.grad
        assert torch.isfinite(g).all() and g.abs().sum() > 0
        with torch.no_grad():
            stepped = fn(ta - 1e-3 * g / g.abs().max(), tb).sum()
        assert stepped < loss
    # coincident points: gradient still finite
    same = torch.tensor(a, requires_grad=True)
    chamfer_torch(same, torch.tensor(a)).sum().backward()
    assert torch.isfinite(same.grad).all()


def test_distance_torch_bad_shapes():
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        chamfer_torch(torch.zeros(4, 3), torch.zeros(1, 4, 3))
    with pytest.raises(ValueError, match="batch size"):
        emd_torch(torch.zeros(2, 4, 3), torch.zeros(3, 4, 3))
    with pytest.raises(ValueError, match="N == M"):
        emd_torch(torch.zeros(1, 4, 3), torch.zeros(1, 5, 3), method="exact")
