"""The smooth goal (goal.ply): the prior's shape as a solid with the planned balls' volume, sampled as a
cloud and as its visible surface; and connected pieces of clouds."""

import math

import numpy as np
import pytest

from pipeline.geometry.pieces import count_pieces, piece_labels, piece_sizes
from pipeline.prior import shape_prior
from pipeline.prior.goal import BALL_VOLUME, SHELL, goal_for, smooth_goal, solid_from_cloud
from pipeline.world.balls import sample_ball
from pipeline.world.base import CELL_SIZE

PAPER = ["X", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery"]


@pytest.fixture(scope="module")
def goals():
    return {name: goal_for(name, shape_prior(name).cells()) for name in PAPER}


@pytest.mark.parametrize("name", PAPER)
def test_goal_has_the_planned_balls_volume_and_fits_the_workspace(goals, name):
    g = goals[name]
    prior = shape_prior(name)
    m = g.made
    assert m["balls"] == len(prior.cells()) and m["volume_m3"] == pytest.approx(len(prior.cells()) * BALL_VOLUME)
    c = g.cloud.astype(np.float64)
    assert c.shape == (4096, 3) and g.cloud.dtype == np.float32
    assert np.all(np.abs(c[:, :2]) <= 2.5 * CELL_SIZE + 1e-6) and c[:, 2].min() >= 0 and c[:, 2].max() <= 0.075
    assert m["volume_ratio"] == pytest.approx(1.0, abs=0.01)
    assert c[:, 2].min() < 0.002  # it rests on the table


def test_goal_volume_counted_on_a_lattice(goals):
    """Independent of the goal's own volume estimate: count the lattice points inside the prior's solid
    scaled as recorded (about the recorded footprint centre); they fill the balls' volume within 2%."""
    step = 0.0005
    ax = np.arange(-0.0375 + step / 2, 0.0375, step)
    zs = np.arange(step / 2, 0.075, step)
    for name in ("X", "column", "pyramid", "chair"):
        m = goals[name].made
        s = np.array([m["scale_xy"], m["scale_xy"], m["scale_z"]])
        c = np.array([*m["centre_m"], 0.0])
        solid = shape_prior(name).solid
        count = 0
        for z in zs:  # one layer at a time keeps the memory small
            X, Y = np.meshgrid(ax, ax, indexing="ij")
            p = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
            count += int(solid(c + (p - c) / s).sum())
        assert count * step ** 3 == pytest.approx(m["volume_m3"], rel=0.02), name


def test_flat_shapes_come_down_and_tall_ones_keep_their_height(goals):
    ball_top = CELL_SIZE  # a placed ball stands 1.5 cm high
    for name in ("X", "line"):
        assert goals[name].cloud[:, 2].max() < 0.8 * ball_top  # lower than the balls: a press reaches it
    for name in ("flower", "airplane"):  # flat, but for the flower's raised centre and the airplane's fin
        assert np.median(goals[name].cloud[:, 2]) < 0.5 * ball_top
    for name in ("column", "chair", "pottery"):  # tall shapes keep their proportions (isotropic scale)
        m = goals[name].made
        assert m["scale_z"] == pytest.approx(m["scale_xy"], abs=0.05), name
        assert goals[name].cloud[:, 2].max() > 0.75 * 4 * CELL_SIZE  # most of its four stacked layers


def test_goal_is_deterministic_and_recorded(goals):
    again = smooth_goal(shape_prior("X"), shape_prior("X").cells(), seed=0)
    assert np.array_equal(again.cloud, goals["X"].cloud) and again.made == goals["X"].made
    other = smooth_goal(shape_prior("X"), shape_prior("X").cells(), seed=1)
    assert not np.array_equal(other.cloud, again.cloud)
    m = again.made
    assert m["prior"] == "x" and m["solid"] == "template mask" and m["method"].startswith("prior shape scaled")
    assert {"scale_xy", "scale_z", "fit_emd_mm", "params", "seed"} <= set(m)


def test_the_x_goal_is_one_piece_of_two_crossing_bars(goals):
    g = goals["X"].cloud.astype(np.float64)
    assert count_pieces(g, 0.003) == 1
    diag = np.abs(g[:, 0] - g[:, 1]) / math.sqrt(2)
    anti = np.abs(g[:, 0] + g[:, 1]) / math.sqrt(2)
    assert np.all(np.minimum(diag, anti) < 0.7 * CELL_SIZE / 2 + 1e-3)  # every point on one of the bars


def test_surface_points_lie_on_the_solid_boundary(goals):
    from scipy.spatial import cKDTree

    g = goals["column"]
    inner = cKDTree(g.cloud.astype(np.float64))
    surf = g.surface.astype(np.float64)
    assert len(surf) >= 1000
    centre = g.cloud[:, :2].mean(0)
    radial = np.hypot(*(surf[:, :2] - centre).T)
    top = surf[:, 2] > g.cloud[:, 2].max() - 2 * SHELL
    side = radial > radial.max() - 2 * SHELL
    assert np.mean(top | side) > 0.95  # on the top face or the side wall, not inside
    assert inner.query(surf)[0].max() < 0.004  # and they are points of the solid


def test_solid_from_a_surface_cloud_is_filled():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(4000, 3))
    shell = 0.01 * v / np.linalg.norm(v, axis=1, keepdims=True) + np.array([0, 0, 0.012])
    inside = solid_from_cloud(shell)
    assert inside(np.array([[0.0, 0.0, 0.012], [0.0, 0.004, 0.012]])).all()
    assert not inside(np.array([[0.03, 0.0, 0.012], [0.0, 0.0, 0.03]])).any()


def test_pieces_of_touching_and_separate_balls():
    rng = np.random.default_rng(0)
    ball = sample_ball(rng, 400).astype(np.float64)
    link = 0.0033  # about the coupling link at `default` (3.2 mm, pipeline.world.coupling), 400 particles a ball
    touching = np.concatenate([ball, ball + [0.015, 0, 0]])
    apart = np.concatenate([ball, ball + [0.022, 0, 0]])  # 7 mm apart: the X's diagonal neighbours
    assert count_pieces(touching, link) == 1 and count_pieces(apart, link) == 2
    crumb = np.concatenate([touching, [[0.05, 0.05, 0.0], [0.0505, 0.05, 0.0]]])
    assert count_pieces(crumb, link) == 2 and count_pieces(crumb, link, min_points=10) == 1
    assert piece_sizes(crumb, link)[:2] == [800, 2]
    labels = piece_labels(apart, link)
    assert set(labels[:400]) == {labels[0]} and labels[0] != labels[-1]
