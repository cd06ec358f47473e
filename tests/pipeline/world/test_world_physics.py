"""Physics of the simulated clay world at the ci preset: plastic squeezes, gravity, contact, stability.

Extents are measured on particle positions (metres). Volume is sum over particles of J (current over
rest volume; plastic flow is isochoric) times the rest volume, cross-checked by the convex hull of a
squeezed ball (which stays convex).
"""

import math

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.trial import TrialReader, TrialWriter
from pipeline.world.balls import sample_ball
from pipeline.world.base import WORLDS, Grasp, make_world
from pipeline.world.config import load_preset
from pipeline.world.mpm import MPMSolver, SimulationDiverged
from pipeline.world.sim import SimWorld

SQUEEZE = Grasp(0.0, 0.0, 0.01, 0.0, 0.008)  # one ball, 1.5 cm wide, squeezed to 8 mm along x


def _extent(x: np.ndarray, axis: np.ndarray) -> float:
    return float(np.ptp(x @ axis))


X, Y, Z = np.eye(3)


@pytest.fixture(scope="module")
def one_ball():
    """A ci world with one ball resting at cell (2, 2, 0), and its snapshot; compiles the kernel once."""
    world = SimWorld("ci", seed=0)
    world.place_ball((2, 2, 0))
    return world, world.snapshot()


@pytest.fixture(scope="module")
def squeezed(one_ball):
    world, snap = one_ball
    world.restore(snap)
    before = world.particles()
    world.grasp(SQUEEZE)
    after = world.particles()
    world.solver.run(round(0.1 / world.config.dt))  # a further 0.1 s at rest: the shape stays
    later = world.particles()
    return before, after, later, world.volume() / world.rest_volume()


def test_squeeze_is_plastic_and_shrinks_closing_axis(squeezed):
    before, after, later, _ = squeezed
    w0, w1, w2 = (_extent(x, X) for x in (before, after, later))
    assert 0.013 < w0 < 0.016  # a 1.5 cm ball
    assert w1 < 0.65 * w0  # squeezed to about d = 8 mm (particle extent)
    assert abs(w1 - SQUEEZE.d) < 0.003
    assert abs(w2 - w1) < 0.0005  # stays deformed after release


def test_squeeze_grows_the_other_axes(squeezed):
    before, after, _, _ = squeezed
    assert _extent(after, Y) > 1.2 * _extent(before, Y)
    assert after[:, 2].max() > before[:, 2].max() + 0.001  # pushed up between the plates
    assert after[:, 2].min() < 0.002  # still on the table


def test_squeeze_conserves_volume_within_5_percent(squeezed):
    before, after, _, vol_ratio = squeezed
    assert abs(vol_ratio - 1.0) < 0.05
    # independent check: a squeezed ball stays convex, so its convex hull measures its volume
    from scipy.spatial import ConvexHull

    assert abs(ConvexHull(after).volume / ConvexHull(before).volume - 1.0) < 0.05


def test_squeeze_without_plasticity_springs_back(one_ball):
    elastic = SimWorld(load_preset("ci", {"material.plasticity": False}), seed=0)
    elastic.place_ball((2, 2, 0))
    w0 = _extent(elastic.particles(), X)
    elastic.grasp(SQUEEZE)
    w1 = _extent(elastic.particles(), X)
    assert w1 > 0.9 * w0  # springs back (mostly), while the plastic ball stayed below 0.65 w0
    assert abs(elastic.volume() / elastic.rest_volume() - 1.0) < 0.05


def test_rotated_grasp_squeezes_along_its_rotated_axis(one_ball):
    world, snap = one_ball
    world.restore(snap)
    rz = math.pi / 4
    a = np.array([math.cos(rz), math.sin(rz), 0.0])
    b = np.array([-math.sin(rz), math.cos(rz), 0.0])
    before = world.particles()
    world.grasp(Grasp(0.0, 0.0, 0.01, rz, 0.008))
    after = world.particles()
    assert _extent(after, a) < 0.65 * _extent(before, a)
    assert _extent(after, b) > 1.2 * _extent(before, b)
    assert abs(_extent(after, X) - _extent(after, Y)) < 0.003  # symmetric about the diagonal, unlike SQUEEZE


def test_grasp_away_from_clay_moves_nothing(one_ball):
    world, snap = one_ball
    world.restore(snap)
    before = world.particles()
    steps = world.substeps_run
    world.grasp(Grasp(0.05, 0.05, 0.02, 0.0, 0.01))
    assert world.last_action["contact"] is False
    assert world.substeps_run == steps
    np.testing.assert_array_equal(world.particles(), before)


def test_ball_over_occupied_cell_rests_on_it(one_ball):
    world, snap = one_ball
    world.restore(snap)
    world.place_ball((2, 2, 1))
    top = world.particles()[-world.config.particles_per_ball:]
    assert 0.018 < top[:, 2].mean() < 0.026  # centre about 2.25 cm up: on the first ball
    assert top[:, 2].min() > 0.01
    world.place_ball((2, 2, 0))  # the cell index only names the column: it lands on top of the stack
    third = world.particles()[-world.config.particles_per_ball:]
    assert third[:, 2].mean() > 0.032


def test_ball_over_empty_cell_falls_to_the_table(one_ball):
    world, snap = one_ball
    world.restore(snap)
    world.place_ball((0, 4, 3))  # k = 3, but nothing is below it
    ball = world.particles()[-world.config.particles_per_ball:]
    np.testing.assert_allclose(ball[:, :2].mean(0), [-0.03, 0.03], atol=0.002)
    assert ball[:, 2].min() < 0.002
    assert 0.005 < ball[:, 2].mean() < 0.009


def test_free_fall_lands_on_the_table_or_on_clay(one_ball):
    """Released 3 cm up, a ball falls under gravity and stops on what is below it (no tunnelling)."""
    world, snap = one_ball
    world.restore(snap)
    cfg = world.config
    rng = np.random.default_rng(1)
    n = cfg.particles_per_ball
    world.solver.add_particles(sample_ball(rng, n) + np.array([0.0, 0.0, 0.045], np.float32))  # over the ball
    world.solver.add_particles(sample_ball(rng, n) + np.array([0.03, 0.0, 0.035], np.float32))  # over the table
    z0 = world.particles()[-2 * n:, 2].mean()
    world.solver.run(round(0.04 / cfg.dt))
    assert world.particles()[-2 * n:, 2].mean() < z0 - 0.004  # falling
    world.solver.run(round(0.2 / cfg.dt))
    x = world.particles()
    on_clay, on_table = x[-2 * n:-n], x[-n:]
    assert on_clay[:, 2].min() > 0.008 and on_clay[:, 2].mean() > 0.016
    # grid-based contact stops a falling body within about one cell (5 mm at ci) of the table
    assert on_table[:, 2].min() < 0.75 * cfg.dx and on_table[:, 2].mean() < 0.012
    assert np.abs(world.solver.state()["v"]).max() < 0.05  # at rest


def test_long_run_has_no_nan_or_escape():
    world = SimWorld("ci", seed=2)
    for cell in [(1, 2, 0), (2, 2, 0), (3, 2, 0), (2, 1, 0), (2, 3, 0), (2, 2, 1)]:
        world.place_ball(cell)
    for g in [Grasp(0.0, 0.0, 0.012, 0.0, 0.02), Grasp(0.0, 0.0, 0.012, -math.pi / 2, 0.02),
              Grasp(0.01, 0.0, 0.02, 0.3, 0.006), Grasp(-0.01, 0.01, 0.011, -1.2, 0.012)]:
        world.grasp(g)
    world.solver.run(round(0.5 / world.config.dt))
    x = world.particles()
    assert np.isfinite(x).all()
    assert (np.abs(x[:, :2]) < 0.06).all() and x[:, 2].min() > -0.003 and x[:, 2].max() < 0.08
    assert abs(world.volume() / world.rest_volume() - 1.0) < 0.05
    assert np.abs(world.solver.state()["v"]).max() < 0.05
    assert world.substeps_run > 2500


def test_same_seed_gives_the_same_result():
    def run(seed):
        w = make_world("sim", preset="ci", seed=seed)
        w.place_ball((2, 2, 0))
        w.place_ball((3, 2, 0))
        w.grasp(Grasp(0.008, 0.0, 0.01, 0.2, 0.01))
        return w.particles()

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_divergence_raises_instead_of_returning_garbage(one_ball):
    world, snap = one_ball
    cfg = load_preset("ci")
    cfg.dt = 0.01  # far beyond the stability limit (load_preset would refuse it)
    solver = MPMSolver(cfg, capacity=200)
    solver.add_particles(snap["state"]["x"][:128])
    with pytest.raises(SimulationDiverged):
        solver.run(200)


def test_unstable_time_step_is_refused_at_load():
    with pytest.raises(InputError, match="dt"):
        load_preset("ci", {"dt": 0.01})


# --- refusals ----------------------------------------------------------------------------------------
BAD_GRASPS = {
    "below_table": Grasp(0.0, 0.0, 0.005, 0.0, 0.01),  # plates 2 cm tall centred at 5 mm
    "on_table_edge": Grasp(0.0, 0.0, 0.0099, 0.0, 0.01),
    "d_too_large": Grasp(0.0, 0.0, 0.02, 0.0, 0.06),
    "d_too_small": Grasp(0.0, 0.0, 0.02, 0.0, 0.002),
    "x_outside": Grasp(0.07, 0.0, 0.02, 0.0, 0.01),
    "y_outside": Grasp(0.0, -0.09, 0.02, 0.0, 0.01),
    "z_above": Grasp(0.0, 0.0, 0.1, 0.0, 0.01),
    "rz_outside": Grasp(0.0, 0.0, 0.02, 2.0, 0.01),
    "nan": Grasp(float("nan"), 0.0, 0.02, 0.0, 0.01),
}


@pytest.mark.parametrize("name", sorted(BAD_GRASPS))
def test_grasp_refused_before_any_simulation_step(one_ball, name):
    world, snap = one_ball
    world.restore(snap)
    before = world.particles()
    steps = world.substeps_run
    with pytest.raises(InputError):
        world.grasp(BAD_GRASPS[name])
    assert world.substeps_run == steps
    np.testing.assert_array_equal(world.particles(), before)


def test_grasp_refused_loses_nothing_in_the_trial_directory(one_ball, tmp_path):
    world, snap = one_ball
    world.restore(snap)
    writer = TrialWriter.create(tmp_path / "t", prompt="ball", seed=0, config=world.config.to_dict(), source="demo")
    cloud = world.particles()
    writer.write_step(0, action={"kind": "place", "cell": [2, 2, 0]}, cloud=cloud)
    writer.write_step(1, action={"kind": "place", "cell": [2, 2, 1]}, cloud=cloud)
    listing = sorted(p.relative_to(tmp_path) for p in (tmp_path / "t").rglob("*"))
    with pytest.raises(InputError, match="table"):
        world.grasp(BAD_GRASPS["below_table"])
    writer.event("error", reason="grasp refused")
    assert sorted(p.relative_to(tmp_path) for p in (tmp_path / "t").rglob("*")) == listing
    steps = TrialReader(tmp_path / "t").steps()
    assert [s.index for s in steps] == [0, 1]
    np.testing.assert_allclose(steps[1].cloud()[0], cloud, atol=1e-6)


def test_lowest_allowed_grasp_runs(one_ball):
    world, snap = one_ball
    world.restore(snap)
    world.grasp(Grasp(0.0, 0.0, 0.01, 0.0, 0.012))  # plates' lower edge exactly on the table
    assert world.last_action["contact"] is True


def test_world_registry_lists_sim():
    assert "sim" in WORLDS.names()
    with pytest.raises(InputError, match="sim"):
        make_world("robot-that-is-not-there")


@pytest.mark.slow  # compiles the Hencky kernel variant (about 15 s cold)
def test_squeeze_is_plastic_with_hencky_return_mapping():
    world = SimWorld(load_preset("ci", {"material.return_mapping": "hencky"}), seed=0)
    world.place_ball((2, 2, 0))
    w0 = _extent(world.particles(), X)
    world.grasp(SQUEEZE)
    assert _extent(world.particles(), X) < 0.65 * w0
    assert abs(world.volume() / world.rest_volume() - 1.0) < 0.05


def test_open_plate_descending_onto_clay_presses_it_down():
    """A plate whose open position is over clay lands on it on the way down (the descent is simulated)."""
    world = SimWorld("ci", seed=4)
    for cell in [(1, 2, 0), (2, 2, 0), (3, 2, 0)]:
        world.place_ball(cell)
    before = world.particles()
    g = Grasp(0.045, 0.0, 0.012, 0.0, 0.01)  # open 8 cm wide: the far plate comes down on the middle ball
    world.grasp(g)
    after = world.particles()
    assert world.last_action["phases"][0] == "descend"
    under = np.abs(before[:, 0] - 0.0025) < 0.004  # under the far plate (x in [-0.25, 0.75] cm)
    assert after[under, 2].max() < before[under, 2].max() - 0.006  # pressed down toward the plate's lower edge
    assert after[under, 2].max() < g.z - 0.01 + 1.5 * world.config.dx  # near the lower edge (grid contact)
    far_left = before[:, 0] < -0.015  # under no plate: not pressed down (it may be dragged along: clay coheres)
    assert after[far_left, 2].max() > before[far_left, 2].max() - 0.002
    assert abs(world.volume() / world.rest_volume() - 1.0) < 0.05


def test_squeeze_result_agrees_across_presets():
    """Resolution changes the numbers little: the same squeeze at ci, default and fine (one ball)."""
    shapes = {}
    for preset in ("ci", "default", "fine"):
        world = SimWorld(preset, seed=0)
        world.place_ball((2, 2, 0))
        world.grasp(SQUEEZE)
        shapes[preset] = np.ptp(world.particles(), axis=0)
        assert abs(world.volume() / world.rest_volume() - 1.0) < 0.05
    for preset in ("ci", "default"):
        np.testing.assert_allclose(shapes[preset], shapes["fine"], atol=0.0035)
    np.testing.assert_allclose(shapes["default"], shapes["fine"], atol=0.0015)


def test_restore_forgets_the_actions_tried_since_the_snapshot(one_ball):
    """A search tries actions on copies of the state (the oracle's): after restore the world's history,
    and so the noise of its next observation, is what it was at the snapshot, as in a replay without the
    tries."""
    world, snap = one_ball
    world.restore(snap)
    plain = world.observe()
    n = len(world.history)
    world.grasp(SQUEEZE)
    world.restore(snap)
    assert len(world.history) == n
    again = world.observe()
    assert np.array_equal(np.asarray(plain.points), np.asarray(again.points))
