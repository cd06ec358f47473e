"""Coherent point drift: known rigid motions are recovered; the flow field is the displacement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.action_model.flow import cpd_nonrigid, cpd_rigid, flow_field, flow_fields


def _rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("theta", [0.0, 0.3, -0.7])
def test_rigid_cpd_recovers_a_known_rotation_and_translation(rng, theta):
    x = rng.normal(size=(200, 3)) * [0.01, 0.006, 0.004]
    r, t = _rot(theta), np.array([0.004, -0.003, 0.002])
    y = (x @ r.T + t)[rng.permutation(200)]  # target in another order: correspondence is unknown
    res = cpd_rigid(x, y, scale=False)
    assert np.allclose(res.rotation, r, atol=1e-5)
    assert np.allclose(res.translation, t, atol=1e-7)
    assert np.allclose(res.aligned, x @ r.T + t, atol=1e-6)


def test_rigid_cpd_recovers_scale(rng):
    x = rng.normal(size=(150, 3)) * 0.01
    res = cpd_rigid(x, 1.2 * x + 0.001)
    assert res.scale == pytest.approx(1.2, rel=1e-5)


def test_nonrigid_flow_of_a_translation_is_the_translation(rng):
    x = rng.normal(size=(128, 3)) * 0.008
    t = np.array([0.002, 0.001, -0.0015])
    f = flow_field(x, x + t)
    assert f.shape == (128, 3) and f.dtype == np.float32
    assert np.abs(f - t).max() < 1e-5


def test_nonrigid_cpd_follows_a_stretch_better_than_rigid(rng):
    x = rng.normal(size=(128, 3)) * 0.008
    y = x * [1.4, 0.8, 1.0]
    err_nr = np.abs(cpd_nonrigid(x, y).aligned - y).mean()
    err_r = np.abs(cpd_rigid(x, y, scale=False).aligned - y).mean()
    assert err_nr < 0.5 * err_r


def test_batched_flow_and_bad_input(rng):
    s = rng.normal(size=(3, 40, 3)) * 0.01
    out = flow_fields(s, s + 0.001)
    assert out.shape == (3, 40, 3)
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        flow_fields(s[0], s[0])
    with pytest.raises(ValueError, match="share D"):
        cpd_rigid(np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="unknown CPD method"):
        flow_field(s[0], s[0], method="affine")
