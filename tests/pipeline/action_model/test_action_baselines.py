"""VINN, NN-greedy and Random on the latent space of a (tiny, untrained) embedding."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.action_model.baselines import BASELINES, LatentNeighbours, RandomPolicy, embed_batches
from pipeline.action_model.model import create_model
from pipeline.common.errors import InputError

torch.set_num_threads(1)


@pytest.fixture
def setup(rng):
    torch.manual_seed(0)
    model = create_model("dm-tiny").eval()
    n = model.cfg.n_points
    state = (rng.normal(size=(20, n, 3)) * 0.01).astype(np.float32)
    goal = (state * rng.uniform(0.8, 1.2, size=(20, 1, 3))).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(20, 5)).astype(np.float32)
    return model, state, goal, actions


def test_nn_greedy_returns_the_nearest_training_action(setup):
    model, s, g, a = setup
    nn = BASELINES.create("nn_greedy", model=model).fit(s, g, a)
    assert np.array_equal(nn.predict(s, g), a)  # each training item is its own nearest neighbour
    z = embed_batches(model, s, g)
    q = s[:3] + 1e-4
    zq = embed_batches(model, q, g[:3])
    want = a[np.argmin(((zq[:, None] - z[None]) ** 2).sum(-1), axis=1)]
    assert np.array_equal(nn.predict(q, g[:3]), want)


def test_vinn_is_a_weighted_average_of_the_k_nearest(setup):
    model, s, g, a = setup
    vinn = BASELINES.create("vinn", model=model, k=4).fit(s, g, a)
    pred = vinn.predict(s[:5], g[:5])
    assert pred.shape == (5, 5)
    z = embed_batches(model, s, g)
    for i in range(5):
        d = np.sqrt(((z - z[i]) ** 2).sum(1))
        idx = np.argsort(d)[:4]
        assert np.all(pred[i] >= a[idx].min(0) - 1e-6) and np.all(pred[i] <= a[idx].max(0) + 1e-6)
        w = np.exp(-(d[idx] - d[idx].min()) / vinn.temperature)
        assert np.allclose(pred[i], (w[:, None] * a[idx]).sum(0) / w.sum(), atol=1e-5)


def test_random_is_uniform_in_range_and_reproducible():
    x = np.zeros((4000, 8, 3), np.float32)
    p = RandomPolicy(3).predict(x, x)
    assert p.shape == (4000, 5) and p.min() >= -1 and p.max() <= 1
    assert abs(p.mean()) < 0.05 and abs(p.var() - 1 / 3) < 0.02
    assert np.array_equal(p, BASELINES.create("random", seed=3).predict(x, x))


def test_registry_and_bad_input(setup):
    model, s, g, a = setup
    assert BASELINES.names() == ["nn_greedy", "random", "vinn"]
    with pytest.raises(InputError, match="Available"):
        BASELINES.get("knn")
    with pytest.raises(InputError, match="pre-trained embedding"):
        BASELINES.create("vinn")
    with pytest.raises(InputError):
        LatentNeighbours(model, k=0)
    with pytest.raises(ValueError, match=r"\(T, 5\)"):
        LatentNeighbours(model).fit(s, g, a[:, :4])
