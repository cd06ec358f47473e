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
    out = expected_effect(ball, Modification(0, "flatten", (0.0, 0.0, -1.0), 1.0))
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
