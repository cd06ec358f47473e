"""Perception on the clay world's rendered captures (pipeline.world.observe.capture) of ball stacks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pipeline.geometry.distances import chamfer, nearest_distances
from pipeline.perception import PerceptionConfig, perceive
from pipeline.perception.segment import crop_mask
from pipeline.perception.synthetic import balls_particles

observe = pytest.importorskip("pipeline.world.observe", reason="the clay world's capture is not in this checkout")

# 12 balls, 400 particles each (~5k, the default size): a 3 x 3 base, a column of two, one side ball
CELLS = [(i, j, 0) for i in range(1, 4) for j in range(1, 4)] + [(2, 2, 1), (2, 2, 2), (1, 2, 1)]


@pytest.fixture(scope="module")
def particles():
    return balls_particles(CELLS, 400, np.random.default_rng(0))


@pytest.fixture(scope="module")
def capture(particles):
    return observe.capture(particles, np.random.default_rng(1))


@pytest.fixture(scope="module")
def perceived(capture):
    return perceive(capture, seed=0)


def test_perception_capture_recovers_the_clay_within_the_documented_bound(particles, perceived):
    d = nearest_distances(perceived.clay, particles)
    assert d.max() < 0.005 and d.mean() < 0.002
    assert chamfer(perceived.clay, particles) < 0.006
    assert len(perceived.clay) > 1000
    # the perceived clay covers every ball: each ball's centre has clay within a ball diameter
    centres = np.array([particles[i * 400:(i + 1) * 400].mean(0) for i in range(len(CELLS))])
    assert nearest_distances(centres, perceived.clay).max() < 0.015


def test_perception_capture_removes_table_and_background(capture, particles, perceived):
    cfg = PerceptionConfig()
    off_clay = nearest_distances(capture.points, particles) > 0.006
    in_box = crop_mask(capture.points, cfg.bounds_min, cfg.bounds_max)
    assert (off_clay & in_box).sum() > 10000  # the workspace crop alone leaves plenty of table
    kept = cKDTree(capture.points).query(perceived.clay)[0]
    assert kept.max() == 0.0  # perceived clay points are capture points
    assert not (nearest_distances(perceived.clay, particles) > 0.006).any()


def test_perception_capture_cluster_sizes_and_order(perceived):
    assert perceived.clusters.shape == (10, 256, 3)
    assert perceived.clusters_llm.shape == (10, 50, 3)
    keys = [tuple(int(round(v * 1000)) for v in (c[2], c[0], c[1])) for c in perceived.centroids.astype(float)]
    assert keys == sorted(keys)
    assert perceived.centroids[-1, 2] > 0.03  # the top of the column is last


def test_perception_capture_labels_follow_regions_across_a_small_deformation(particles, perceived):
    moved = particles.copy()
    top = moved[:, 2] > 0.03
    moved[top, 2] = 0.03 + (moved[top, 2] - 0.03) * 0.85
    after = perceive(observe.capture(moved, np.random.default_rng(2)), seed=0, previous=perceived)
    _, nn = cKDTree(perceived.clay).query(after.clay)
    assert (after.from_previous[perceived.labels[nn]] == after.labels).mean() > 0.9
    again = perceive(observe.capture(moved, np.random.default_rng(2)), seed=0, previous=perceived)
    np.testing.assert_array_equal(again.clusters, after.clusters)  # deterministic
