"""The action model's pretraining pairs (pipeline.geometry.pairs)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry.distances import chamfer, emd
from pipeline.geometry.pairs import label_pairs, make_modification_pairs, random_modification


def test_modification_pairs_shapes_labels_and_determinism(rng):
    clouds = (rng.normal(size=(5, 64, 3)) * 0.005).astype(np.float32)
    s, n, mods = make_modification_pairs(clouds, 30, np.random.default_rng(1))
    s2, n2, mods2 = make_modification_pairs(clouds, 30, np.random.default_rng(1))
    assert s.shape == n.shape == (30, 64, 3) and s.dtype == np.float32 and len(mods) == 30
    np.testing.assert_array_equal(s, s2)
    np.testing.assert_array_equal(n, n2)
    assert mods == mods2
    assert {m.function for m in mods} == {"lengthen", "shorten", "flatten", "thin"}
    for state, nxt, mod in zip(s, n, mods):
        assert 0 <= mod.cluster < 5
        np.testing.assert_allclose(nxt, mod.apply_to_cloud(state), atol=1e-6)
    cd, em = label_pairs(s, n)
    assert cd.shape == em.shape == (30,)
    assert np.all(cd > 0) and np.all(em > 0)
    for i in (0, 7, 29):
        assert cd[i] == pytest.approx(chamfer(s[i], n[i]))
        assert em[i] == pytest.approx(emd(s[i], n[i]))


def test_modification_pairs_random_modification_is_valid(rng):
    for _ in range(50):
        m = random_modification(rng, cluster=2)
        m.validate(3)
        assert 0.1 <= m.weight <= 1.0
        assert np.linalg.norm(m.direction) == pytest.approx(1.0)


def test_modification_pairs_bad_input(rng):
    with pytest.raises(ValueError, match=r"\(S, P, 3\)"):
        make_modification_pairs(np.zeros((4, 3)), 3, rng)
    with pytest.raises(ValueError, match="n_pairs"):
        make_modification_pairs(np.zeros((1, 4, 3)), 0, rng)
    with pytest.raises(ValueError, match=r"\(P, N, 3\)"):
        label_pairs(np.zeros((2, 4, 3)), np.zeros((2, 5, 3)))
