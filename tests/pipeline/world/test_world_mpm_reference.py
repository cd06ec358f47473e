"""The Taichi MLS-MPM substep against the plain-numpy reference (STYLE.md point 5)."""

import numpy as np
import pytest

from pipeline.world import gripper
from pipeline.world.base import Grasp
from pipeline.world.config import load_preset
from pipeline.world.mpm import PRM_TABLE_MU, MPMSolver, pack_params
from pipeline.world.mpm_reference import reference_substep


def _case(mapping: str, plastic: bool, seed: int = 0):
    """A small grid, two touching balls on the table, a disturbed state, and plates pressing on them."""
    cfg = load_preset("ci", {"grid_n": 20, "domain_size": 0.1, "particles_per_ball": 60,
                             "material.return_mapping": mapping, "material.plasticity": plastic,
                             "substeps_per_launch": 1})
    rng = np.random.default_rng(seed)
    n = 120
    x = np.concatenate([rng.uniform(-0.007, 0.007, (60, 3)) + [-0.004, 0, 0.0075],
                        rng.uniform(-0.007, 0.007, (60, 3)) + [0.006, 0.002, 0.0072]])
    x[:5, 2] = rng.uniform(0.0, 0.001, 5)  # some on the table
    v = rng.normal(0, 0.05, (n, 3))
    v[:5, 2] = -0.2  # moving into the table, with sliding: friction acts
    C = rng.normal(0, 2.0, (n, 3, 3))
    A = np.eye(3) + rng.normal(0, 0.15, (n, 3, 3))  # large elastic strains: many particles yield
    B = A @ np.transpose(A, (0, 2, 1))
    B = B / np.linalg.det(B)[:, None, None] ** (1 / 3)
    J = rng.uniform(0.95, 1.05, n)
    state = {"x": x, "v": v, "C": C, "B": B, "J": J}
    # (plate bottom off the grid planes: a node exactly on a face is inside or not by float32 rounding)
    plates = gripper.plate_vector(Grasp(0.001, 0.0, 0.0113, 0.4, 0.012), cfg, 0.009, close_speed=0.15, vz=-0.1)
    return cfg, {k: a.astype(np.float32) for k, a in state.items()}, plates


def _compare(mapping: str, plastic: bool):
    cfg, state, plates = _case(mapping, plastic)
    solver = MPMSolver(cfg, capacity=200)
    solver.set_state(state)
    solver.set_plates(plates)
    prm = pack_params(cfg)
    ref = state
    for step in range(3):
        ref = reference_substep(ref, prm, plates, t=step * cfg.dt)
    solver.run(3)
    got = solver.state()
    assert not np.allclose(ref["x"], state["x"])  # the case moves
    for key in ("x", "v", "C", "B", "J"):  # float32 kernel vs float64 reference
        scale = np.abs(ref[key]).max()
        err = np.abs(got[key] - ref[key]).max()
        assert err <= 2e-5 * scale + 1e-9, f"{key}: max error {err:.3g} (scale {scale:.3g})"
    return cfg, state, plates, ref


def test_taichi_substep_matches_numpy_reference_cauchy_green_plastic():
    cfg, state, plates, ref = _compare("cauchy_green", plastic=True)
    # the case exercises the return mapping: the deviatoric part of B was cut back for some particles
    dev = lambda B: np.linalg.norm(B - np.trace(B, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3), axis=(1, 2))
    assert (dev(ref["B"]) < 0.8 * dev(state["B"].astype(np.float64))).sum() > 10


def test_taichi_substep_matches_numpy_reference_elastic():
    _compare("cauchy_green", plastic=False)


@pytest.mark.slow  # compiles a second kernel variant (about 15 s cold)
def test_taichi_substep_matches_numpy_reference_hencky():
    _compare("hencky", plastic=True)


def test_reference_case_touches_plates_and_table():
    """The compared case is not vacuous: without the plates, or without table friction, it moves otherwise."""
    cfg, state, plates = _case("cauchy_green", True)
    prm = pack_params(cfg)
    ref = reference_substep(state, prm, plates, 0.0)
    no_plates = reference_substep(state, prm, np.zeros_like(plates), 0.0)
    assert np.abs(no_plates["v"] - ref["v"]).max() > 0.01
    prm_slip = prm.copy()
    prm_slip[PRM_TABLE_MU] = 0.0
    slip = reference_substep(state, prm_slip, plates, 0.0)
    assert np.abs(slip["v"] - ref["v"]).max() > 1e-3
