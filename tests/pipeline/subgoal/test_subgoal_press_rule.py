"""The press rule (pipeline.subgoal.press_rule): where the pad goes, how deep, and turned which way."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.geometry.modify import Modification, apply_modification
from pipeline.subgoal.press_rule import centred_on_run, press_for_flatten


def _bar_surface(rng, n=3000, length=0.06, width=0.015, height=0.015) -> np.ndarray:
    """Points on the visible surface (top and the two long flanks) of a bar along x centred on y = 0."""
    top = np.column_stack([rng.uniform(-length / 2, length / 2, n), rng.uniform(-width / 2, width / 2, n),
                           np.full(n, height)])
    flank = np.column_stack([rng.uniform(-length / 2, length / 2, n), rng.choice([-width / 2, width / 2], n),
                             rng.uniform(0.0, height, n)])
    return np.concatenate([top, flank])


def test_the_pad_goes_to_the_middle_of_the_clay_not_onto_the_flank_a_cluster_covers():
    rng = np.random.default_rng(0)
    clay = _bar_surface(rng)
    flank = clay[(clay[:, 1] < -0.004) & (np.abs(clay[:, 0] - 0.01) < 0.008)]  # a cluster: one side of the bar
    clusters = np.stack([flank[rng.choice(len(flank), 256)]])
    goal = apply_modification(clusters, Modification(0, "flatten", (0.0, 0.0, -1.0), 0.5))
    alone = press_for_flatten(clusters, goal, 0)
    centred = press_for_flatten(clusters, goal, 0, clay=clay)
    assert alone.y < -0.004  # on the flank: the pad would push the bar's clay sideways
    assert abs(centred.y) < 0.0015 and abs(centred.x - alone.x) < 0.003
    assert centred.z == pytest.approx(alone.z) and centred.rz == pytest.approx(alone.rz)
    assert abs(math.remainder(centred.rz - math.pi / 2, math.pi)) < 0.2  # the pad lies along the bar


def test_on_clay_wider_than_a_cell_the_pad_keeps_its_place_but_stays_off_the_edge():
    rng = np.random.default_rng(1)
    slab = np.column_stack([rng.uniform(-0.03, 0.03, 5000), rng.uniform(-0.03, 0.03, 5000), np.full(5000, 0.01)])
    assert np.allclose(centred_on_run(slab, np.array([0.0, -0.01]), math.pi / 2), [0.0, -0.01])
    edge = centred_on_run(slab, np.array([0.0, 0.028]), math.pi / 2)
    assert edge[1] == pytest.approx(0.03 - 0.0075, abs=0.001)  # half a cell inside the slab's edge
    assert np.allclose(centred_on_run(slab, np.array([0.06, 0.06]), math.pi / 2), [0.06, 0.06])  # no clay there
