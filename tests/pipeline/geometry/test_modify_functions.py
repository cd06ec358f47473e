"""The modification API (paper, LLM-Based Sub-Goal Generation), tested by measurement."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.geometry import modify as M
from pipeline.geometry.modify import (MODIFICATIONS, Modification, apply_modification, apply_modifications,
                                      describe_functions, flatten, lengthen, shorten, thin)

WEIGHTS = [0.0, 0.25, 0.5, 1.0]


@pytest.fixture
def blob(rng):
    """An anisotropic cluster of 256 points (float32), resting around z = 3 cm."""
    return (rng.normal(size=(256, 3)) * [0.006, 0.004, 0.005] + [0.01, -0.005, 0.03]).astype(np.float32)


def _extent(cloud, u):
    u = np.asarray(u, float) / np.linalg.norm(u)
    t = np.asarray(cloud, float) @ u
    return t.max() - t.min()


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 2, 0), (1, 1, 0.5), (0, 0, 1)])
def test_lengthen_extent_grows_with_weight(blob, direction):
    ext = [_extent(lengthen(blob, direction, w), direction) for w in WEIGHTS]
    base = _extent(blob, direction)
    np.testing.assert_allclose(ext, [base * (1 + M.GROW * w) for w in WEIGHTS], rtol=1e-5)
    assert all(x < y for x, y in zip(ext, ext[1:]))
    out = lengthen(blob, direction, 1.0)
    np.testing.assert_allclose(out.mean(0), blob.mean(0), atol=1e-6)  # about the centroid
    # the perpendicular extent is untouched
    d = np.asarray(direction, float)
    perp = np.cross(d, [0.3, 0.7, 0.1])
    np.testing.assert_allclose((out - blob) @ perp, 0, atol=1e-7)


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, -1, 0), (1, -1, 1)])
def test_shorten_extent_shrinks_with_weight(blob, direction):
    ext = [_extent(shorten(blob, direction, w), direction) for w in WEIGHTS]
    base = _extent(blob, direction)
    np.testing.assert_allclose(ext, [base * (1 - M.SHRINK * w) for w in WEIGHTS], rtol=1e-5)
    assert all(x > y for x, y in zip(ext, ext[1:]))
    # shorten is lengthen's opposite in sign only: both keep the centroid
    np.testing.assert_allclose(shorten(blob, direction, 0.7).mean(0), blob.mean(0), atol=1e-6)


def test_flatten_lowers_top_never_below_floor(blob):
    floor = blob[:, 2].min()
    tops = []
    for w in WEIGHTS:
        out = flatten(blob, w)
        assert out[:, 2].min() >= floor  # the floor is the cluster's lowest z
        assert out[:, 2].min() == pytest.approx(floor)
        np.testing.assert_array_equal(out[:, :2], blob[:, :2])  # x, y unchanged
        tops.append(out[:, 2].max())
        assert out[:, 2].max() - floor == pytest.approx((1 - M.SHRINK * w) * (blob[:, 2].max() - floor), rel=1e-5)
    assert all(x > y for x, y in zip(tops, tops[1:]))
    # the direction argument is accepted and ignored
    np.testing.assert_array_equal(flatten(blob, 0.5, direction=(1, 0, 0)), flatten(blob, 0.5))


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 1, 0), (1, 1, 0), (1, 1, 5)])
def test_thin_reduces_horizontal_perpendicular_extent(blob, direction):
    d = np.array([direction[0], direction[1], 0.0])
    perp = np.array([-d[1], d[0], 0.0])
    base_perp, base_along, base_z = _extent(blob, perp), _extent(blob, d), _extent(blob, (0, 0, 1))
    ext = [_extent(thin(blob, direction, w), perp) for w in WEIGHTS]
    np.testing.assert_allclose(ext, [base_perp * (1 - M.SHRINK * w) for w in WEIGHTS], rtol=1e-5)
    out = thin(blob, direction, 1.0)
    assert _extent(out, d) == pytest.approx(base_along, rel=1e-5)  # along the direction: kept
    assert _extent(out, (0, 0, 1)) == pytest.approx(base_z, rel=1e-6)  # heights: kept


@pytest.mark.parametrize("name", ["lengthen", "shorten", "flatten", "thin"])
def test_modification_weight_zero_is_identity_and_input_not_mutated(blob, name):
    before = blob.copy()
    fn = MODIFICATIONS.get(name)
    np.testing.assert_allclose(fn(blob, (1, 0.5, 0.2), 0.0), blob, atol=1e-7)
    out = fn(blob, (1, 0.5, 0.2), 0.8)
    np.testing.assert_array_equal(blob, before)  # never mutated
    assert out is not blob and out.shape == blob.shape and out.dtype == blob.dtype
    assert not np.allclose(out, blob)


def test_modification_errors_name_the_field(blob):
    with pytest.raises(InputError, match="weight"):
        lengthen(blob, (1, 0, 0), 1.5)
    with pytest.raises(InputError, match="weight"):
        shorten(blob, (1, 0, 0), -0.1)
    with pytest.raises(InputError, match="weight"):
        flatten(blob, float("nan"))
    with pytest.raises(InputError, match="direction"):
        lengthen(blob, (0, 0, 0), 0.5)
    with pytest.raises(InputError, match="direction"):
        shorten(blob, (np.inf, 0, 0), 0.5)
    with pytest.raises(InputError, match="direction"):
        thin(blob, (0, 0, 1), 0.5)  # no x-y part
    with pytest.raises(ValueError, match=r"\(P, 3\)"):
        lengthen(blob[:, :2], (1, 0, 0), 0.5)


def test_modification_from_dict_validation():
    ok = Modification.from_dict({"cluster": 3, "function": "thin", "direction": [1, 0, 0], "weight": 0.4},
                                n_clusters=10)
    assert ok == Modification(3, "thin", (1.0, 0.0, 0.0), 0.4)
    assert Modification.from_dict(ok.to_dict()) == ok
    flat = Modification.from_dict({"cluster": 0, "function": "flatten", "weight": 1})
    assert flat.direction == (0.0, 0.0, -1.0)
    assert Modification.from_dict({"cluster": 0, "function": "flatten", "direction": [0, 0, 0], "weight": 1})
    cases = [
        ({"cluster": 0, "function": "twist", "direction": [1, 0, 0], "weight": 0.5}, "function",
         "Available: flatten, lengthen, shorten, thin"),
        ({"cluster": 10, "function": "thin", "direction": [1, 0, 0], "weight": 0.5}, "cluster", "0..9"),
        ({"cluster": -1, "function": "thin", "direction": [1, 0, 0], "weight": 0.5}, "cluster", None),
        ({"cluster": 1.5, "function": "thin", "direction": [1, 0, 0], "weight": 0.5}, "cluster", None),
        ({"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": 2}, "weight", None),
        ({"cluster": 0, "function": "lengthen", "direction": [0, 0, 0], "weight": 0.5}, "direction", None),
        ({"cluster": 0, "function": "lengthen", "direction": [1, 0], "weight": 0.5}, "direction", None),
        ({"cluster": 0, "function": "thin", "direction": [0, 0, 1], "weight": 0.5}, "direction", "x-y part"),
        ({"cluster": 0, "function": "flatten", "direction": [0, "up", 0], "weight": 0.5}, "direction", None),
        ({"cluster": 0, "function": "shorten", "direction": [0, float("nan"), 0], "weight": 0.5}, "direction", None),
        ({"cluster": "0", "function": "thin", "direction": [1, 0, 0], "weight": 0.5}, "cluster", None),
        ({"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": "big"}, "weight", None),
        ({"cluster": 0, "function": "lengthen", "direction": [1, 0, 0]}, "weight", "missing"),
        ({"cluster": 0, "function": "lengthen", "direction": [1, 0, 0], "weight": 0.5, "why": "x"}, "why", "Valid"),
    ]
    for d, field, text in cases:
        with pytest.raises(InputError) as e:
            Modification.from_dict(d, n_clusters=10)
        assert f"field '{field}'" in str(e.value)
        if text:
            assert text in str(e.value)


def test_apply_modification_to_one_cluster_of_a_stack(rng):
    clusters = rng.normal(size=(10, 256, 3)).astype(np.float32) * 0.005
    before = clusters.copy()
    mod = Modification(4, "lengthen", (0, 0, 1), 1.0, volume="paper")
    out = apply_modification(clusters, mod)
    np.testing.assert_array_equal(clusters, before)
    np.testing.assert_array_equal(np.delete(out, 4, 0), np.delete(clusters, 4, 0))
    np.testing.assert_allclose(out[4], lengthen(clusters[4], (0, 0, 1), 1.0))
    both = apply_modifications(clusters, [mod, Modification(4, "shorten", (0, 0, 1), 1.0, volume="paper")])
    np.testing.assert_allclose(both[4], clusters[4], atol=1e-7)  # x2 then x0.5 along z
    with pytest.raises(InputError, match="cluster"):
        apply_modification(clusters, Modification(10, "thin", (1, 0, 0), 0.5))


def test_modification_registry_describes_every_function():
    text = describe_functions()
    assert MODIFICATIONS.names() == ["flatten", "lengthen", "shorten", "thin"]
    for name in MODIFICATIONS.names():
        assert f"'{name}':" in text
    with pytest.raises(InputError, match="Available"):
        MODIFICATIONS.get("squash")
