"""The rule reasoner joins separate pieces (pipeline.subgoal.join) and scores flattening as clay spreads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.geometry.modify import Modification
from pipeline.subgoal.join import join_modifications
from pipeline.subgoal.search import PieceCounter, expected_effect, greedy_modifications


def _ball(rng, centre, r=0.0075, n=256) -> np.ndarray:
    """Evenly spread surface points of a ball resting on the table (perception downsamples evenly), with
    0.2 mm of noise."""
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / n), math.pi * (1 + 5 ** 0.5) * i
    v = np.column_stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)]) * r
    return v + rng.normal(scale=2e-4, size=v.shape) + np.array([centre[0], centre[1], r])


def _bar(rng, start, end, n=2048, width=0.012, height=0.012) -> np.ndarray:
    t = rng.uniform(size=(n, 1))
    p = np.asarray(start) + t * (np.asarray(end) - np.asarray(start))
    return np.column_stack([p[:, 0], p[:, 1] + rng.uniform(-width / 2, width / 2, n),
                            rng.uniform(0, height, n)])


def test_piece_counter_sees_separate_balls_and_one_bar():
    rng = np.random.default_rng(0)
    apart = np.stack([_ball(rng, (x, 0.0)) for x in (-0.021, 0.0, 0.021)])  # 6 mm gaps, as on the X's diagonal
    count = PieceCounter(apart)
    assert count(apart) == 3
    touching = np.stack([_ball(rng, (x, 0.0)) for x in (-0.015, 0.0, 0.015)])  # the grid's face neighbours
    assert PieceCounter(touching)(touching) == 1


def test_separate_balls_are_lengthened_toward_each_other_nearest_gap_first():
    rng = np.random.default_rng(1)
    clusters = np.stack([_ball(rng, (-0.021, 0.0)), _ball(rng, (0.0, 0.0)), _ball(rng, (0.024, 0.0))])
    template = _bar(rng, (-0.03, 0.0), (0.03, 0.0))
    mods = join_modifications(clusters, template)
    assert {m.function for m in mods} == {"lengthen"} and all(m.weight == 1.0 for m in mods)
    assert mods[0].cluster in (0, 1)  # the 6 mm gap before the 9 mm one
    nearest = {0: 1, 1: 0, 2: 1}  # the other ball across the smaller gap
    for m in mods:
        toward = np.sign(clusters[nearest[m.cluster], :, 0].mean() - clusters[m.cluster, :, 0].mean())
        assert m.direction[0] == pytest.approx(toward, abs=0.02) and abs(m.direction[1]) < 0.05
    # the expected effect of lengthening both neighbours of the first gap joins them
    arr = clusters.copy()
    for m in mods:
        if m.cluster in (0, 1):
            arr[m.cluster] = expected_effect(clusters[m.cluster], m)
    assert PieceCounter(clusters)(arr) < PieceCounter(clusters)(clusters)


def test_no_join_for_clay_already_in_as_many_pieces_as_the_shape_or_when_unavailable():
    rng = np.random.default_rng(2)
    touching = np.stack([_ball(rng, (x, 0.0)) for x in (-0.015, 0.0, 0.015)])
    assert join_modifications(touching, _bar(rng, (-0.02, 0.0), (0.02, 0.0))) == []
    apart = np.stack([_ball(rng, (-0.011, 0.0)), _ball(rng, (0.011, 0.0))])
    template = _bar(rng, (-0.02, 0.0), (0.02, 0.0))
    mods = join_modifications(apart, template)
    assert len(mods) == 2
    assert join_modifications(apart, template, exclude=[m.to_dict() for m in mods]) == []
    two = np.concatenate([_bar(rng, (-0.03, -0.03), (-0.01, -0.03)), _bar(rng, (0.01, 0.03), (0.03, 0.03))])
    far = np.stack([_ball(rng, (-0.03, 0.0)), _ball(rng, (0.03, 0.0))])  # 45 mm apart: out of reach
    assert join_modifications(far, two) == [] and join_modifications(far, template) == []


def test_a_tall_cluster_is_not_squeezed_again_to_join():
    rng = np.random.default_rng(3)
    tall = _ball(rng, (-0.011, 0.0)) * np.array([0.5, 1.0, 2.5])  # squeezed thin across x, raised
    tall[:, 0] += -0.011 * 0.5
    clusters = np.stack([tall, _ball(rng, (0.011, 0.0))])
    mods = join_modifications(clusters, _bar(rng, (-0.02, 0.0), (0.02, 0.0)))
    assert [m.cluster for m in mods] == [1]


def test_flatten_spreads_a_ball_on_the_table_by_the_height_it_loses():
    rng = np.random.default_rng(4)
    ball = _ball(rng, (0.0, 0.0))
    ball = ball[ball[:, 2] > 0.003]  # perception crops the table's lowest millimetres
    out = expected_effect(ball, Modification(0, "flatten", (0.0, 0.0, -1.0), 1.0, volume="paper"))
    top0 = np.quantile(ball[:, 2], 0.9)
    top1 = np.quantile(out[:, 2], 0.9)
    spread = np.ptp(out[:, 0]) / np.ptp(ball[:, 0])
    assert spread == pytest.approx(math.sqrt(top0 / top1), rel=1e-6)  # heights from the table, not the crop
    assert 1.0 < spread < math.sqrt(2.0)


def test_greedy_search_counts_pieces_when_asked():
    rng = np.random.default_rng(5)
    clusters = np.stack([_ball(rng, (-0.0105, 0.0)), _ball(rng, (0.0105, 0.0))])
    template = _bar(rng, (-0.02, 0.0), (0.02, 0.0), height=0.01)
    with_pieces = greedy_modifications(clusters, template, max_modifications=1)
    without = greedy_modifications(clusters, template, max_modifications=1, topology_weight=0.0)
    assert with_pieces.distances[0] > without.distances[0]  # two pieces where the shape has one
    assert with_pieces.distances[0] == pytest.approx(without.distances[0] * 1.1)


def _x_plan():
    from pipeline.prior import shape_prior
    from pipeline.prior.goal import goal_for

    cells = shape_prior("X", seed=0).body_cells()
    return cells, np.asarray(goal_for("X", cells).cloud, np.float64)


def _placed(rng, cells) -> np.ndarray:
    from pipeline.world.base import cell_center

    return np.stack([_ball(rng, cell_center(tuple(c))[:2]) for c in cells])


def test_the_placed_xs_balls_are_lengthened_along_their_bars_all_but_the_crossing():
    from pipeline.subgoal.join import bar_lengthenings, unworked_balls

    rng = np.random.default_rng(4)
    cells, goal = _x_plan()
    clusters = _placed(rng, cells)
    balls = unworked_balls(clusters, goal, cells)
    assert {b for b, _ in balls} == {(c[0], c[1]) for c in cells} - {(2, 2)}  # where the bars cross: no one axis
    mods = bar_lengthenings(clusters, goal, cells)
    assert len(mods) == 8 and {m.function for m in mods} == {"lengthen"} and all(m.weight == 1.0 for m in mods)
    for m in mods:
        i, j = cells[m.cluster][:2]
        bar = np.array([1.0, 1.0]) if i == j else np.array([1.0, -1.0])  # the diagonal the ball lies on
        assert abs(np.dot(m.direction[:2], bar / np.linalg.norm(bar))) == pytest.approx(1.0, abs=0.02)
    assert bar_lengthenings(clusters, goal, cells, exclude=mods[:3]) == mods[3:]


def test_a_squeezed_ball_is_worked_a_press_ends_the_pass_and_a_line_flower_or_stack_has_none():
    from pipeline.prior import shape_prior
    from pipeline.prior.goal import goal_for
    from pipeline.subgoal.join import bar_lengthenings, unworked_balls
    from pipeline.world.base import cell_center

    rng = np.random.default_rng(5)
    cells, goal = _x_plan()
    clusters = _placed(rng, cells)
    first = [list(c) for c in cells].index([0, 0, 0])
    centre = np.array([*cell_center((0, 0, 0))[:2], 0.0])
    across = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    q = clusters[first] - centre
    squeezed = centre + q - 0.4 * np.outer(q @ across, across)  # 60% as wide across its bar
    squeezed[:, 2] *= 1.2  # and taller
    pressed = clusters[first].copy()
    pressed[:, 2] *= 0.6  # lower
    arr = clusters.copy()
    arr[first] = squeezed  # worked: the other seven are still to lengthen
    assert {b for b, _ in unworked_balls(arr, goal, cells)} == {(c[0], c[1]) for c in cells} - {(2, 2), (0, 0)}
    assert first not in {m.cluster for m in bar_lengthenings(arr, goal, cells)}
    arr[first] = pressed  # pressing has begun: the pass is over
    assert unworked_balls(arr, goal, cells) == [] and bar_lengthenings(arr, goal, cells) == []
    for shape in ("line", "flower"):  # side-by-side neighbours touch when placed (the flower's have diagonal ones too)
        plan = shape_prior(shape, seed=0).body_cells()
        assert bar_lengthenings(_placed(rng, plan), np.asarray(goal_for(shape, plan).cloud), plan) == []
    stack = [[2, 2, 0], [2, 2, 1], [3, 3, 0]]
    clay = _placed(rng, stack)
    assert unworked_balls(clay, np.concatenate([clay[0], clay[2]]), stack) == []


def test_grasp_rule_widths_ignore_the_captures_outliers():
    from pipeline.geometry.modify import apply_modification
    from pipeline.subgoal.grasp_rule import grasp_for

    rng = np.random.default_rng(6)
    ball = _ball(rng, (0.0, 0.0))
    stray = ball.copy()
    stray[:2, 1] = [0.0125, -0.0125]  # two depth-noise points 5 mm outside the ball across the squeeze
    m = Modification(cluster=0, function="lengthen", direction=(1.0, 0.0, 0.0), weight=1.0)
    d = [grasp_for(m, s, apply_modification(s[None], m)[0], z_min=0.0101).d for s in (ball, stray)]
    assert d[1] == pytest.approx(d[0], abs=2e-4)
    assert d[0] == pytest.approx(0.5 * 0.015, abs=8e-4)  # half the ball's width: weight 1 doubles its length
