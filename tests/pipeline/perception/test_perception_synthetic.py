"""Perception on synthetic scenes (no renderer): isolation, clusters, order, determinism, errors, files."""

from __future__ import annotations

import colorsys

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from pipeline.common.errors import InputError
from pipeline.common.io import write_ply
from pipeline.geometry.distances import chamfer, nearest_distances
from pipeline.perception import (Perceived, PerceptionConfig, clusters_to_text, perceive, perceive_file,
                                 text_to_clusters)
from pipeline.perception.cluster import cluster_order
from pipeline.perception.segment import color_mask, rgb_to_hsv, statistical_outlier_mask
from pipeline.perception.synthetic import balls_particles, surface_particles, synthetic_capture
from pipeline.world.base import Capture

CELLS = [(i, j, 0) for i in range(1, 4) for j in range(1, 4)] + [(2, 2, 1), (2, 2, 2), (1, 2, 1)]


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(7)
    particles = balls_particles(CELLS, 1200, rng)
    return particles, synthetic_capture(particles, rng)


@pytest.fixture(scope="module")
def perceived(scene):
    return perceive(scene[1], seed=3)


def _order_key(c):
    return tuple(int(round(v * 1000)) for v in (c[2], c[0], c[1]))


def test_perception_cluster_shapes_counts_and_dtypes(perceived):
    p = perceived
    assert p.clusters.shape == (10, 256, 3) and p.clusters.dtype == np.float32
    assert p.clusters_llm.shape == (10, 50, 3) and p.clusters_llm.dtype == np.float32
    assert p.centroids.shape == (10, 3)
    m = len(p.clay)
    assert p.clay.shape == (m, 3) and p.colors.shape == (m, 3) and p.labels.shape == (m,)
    assert set(np.unique(p.labels)) == set(range(10))
    np.testing.assert_array_equal(p.clusters_llm, p.clusters[:, :50])  # the FPS prefix
    for i in range(10):
        members = p.clay[p.labels == i]
        np.testing.assert_allclose(p.centroids[i], members.mean(0), atol=1e-6)
        # every resampled point is a member (enough members here: no padding)
        assert nearest_distances(p.clusters[i], members).max() < 1e-7
    d = p.to_npz_dict()
    assert sorted(d) == ["centroids", "clay", "clusters", "clusters_llm", "labels"]
    back = Perceived.from_npz_dict(d)
    np.testing.assert_array_equal(back.clusters, p.clusters)


def test_perception_cluster_order_rule_holds(perceived):
    keys = [_order_key(c) for c in perceived.centroids.astype(np.float64)]
    assert keys == sorted(keys)
    # cluster 0 is at the bottom, the last at the top (the stacked column (2, 2, 2))
    assert perceived.centroids[0, 2] == perceived.centroids[:, 2].min()
    assert perceived.centroids[-1, 2] > 0.03


def test_cluster_order_ties_break_by_x_then_y():
    c = np.array([[0.010, 0.0, 0.0204], [-0.010, 0.005, 0.0196], [-0.010, -0.005, 0.0201], [0.0, 0.0, 0.005]])
    # z 20.4/19.6/20.1 mm round to 20 mm -> ties broken by x, then y
    np.testing.assert_array_equal(cluster_order(c), [3, 2, 1, 0])
    assert cluster_order(np.array([[0, 0, 0.0016], [0.02, 0, 0.0014]])).tolist() == [1, 0]  # 2 mm vs 1 mm


def test_perception_isolates_clay_from_table_background_and_strays(scene, perceived):
    particles, capture = scene
    surf = particles[surface_particles(particles)]
    # every kept point is clay: within 4 noise sigmas (2 mm) of the clay's outer particles
    assert nearest_distances(perceived.clay, surf).max() < 0.002
    assert (perceived.clay[:, 2] > -0.002).all()
    # and most clay points of the capture are kept
    is_clay_pt = nearest_distances(capture.points, surf) < 0.002
    is_clay_pt &= color_mask(capture.colors, PerceptionConfig())
    assert len(perceived.clay) >= 0.95 * is_clay_pt.sum()
    assert chamfer(perceived.clay, surf) < 0.0015


def test_perception_deterministic_for_a_seed(scene):
    a = perceive(scene[1], seed=11)
    b = perceive(scene[1], seed=11)
    for key, value in a.to_npz_dict().items():
        np.testing.assert_array_equal(value, b.to_npz_dict()[key], err_msg=key)


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_perception_previous_keeps_labels_under_small_deformation(scene, perceived, seed):
    particles, _ = scene
    rng = np.random.default_rng(seed)
    moved = particles.copy()
    top = moved[:, 2] > 0.03
    moved[top, 2] = 0.03 + (moved[top, 2] - 0.03) * 0.8  # a small squash of the top ball
    moved += rng.normal(0, 2e-4, moved.shape).astype(np.float32)
    cap2 = synthetic_capture(moved, rng)
    after = perceive(cap2, seed=seed, previous=perceived)
    # each new clay point's region vs the region of the nearest old clay point, through from_previous
    _, nn = cKDTree(perceived.clay).query(after.clay)
    assert sorted(after.from_previous.tolist()) == list(range(10))
    agree = (after.from_previous[perceived.labels[nn]] == after.labels).mean()
    assert agree > 0.9
    keys = [_order_key(c) for c in after.centroids.astype(np.float64)]
    assert keys == sorted(keys)  # the order rule still holds with a warm start
    # regions above the flat bottom layer are unambiguous in the order: they keep their index
    assert after.from_previous[7:].tolist() == [7, 8, 9]
    assert "from_previous" in after.to_npz_dict() and perceived.from_previous is None


def test_perception_too_few_clay_points_is_a_clear_error(rng):
    table = np.column_stack([rng.uniform(-0.05, 0.05, (500, 2)), np.zeros(500)])
    pts = np.concatenate([table, [[0, 0, 0.01]] * 5]).astype(np.float32)
    cols = np.concatenate([np.tile([0.78, 0.78, 0.76], (500, 1)), np.tile([0.8, 0.45, 0.26], (5, 1))])
    with pytest.raises(InputError, match=r"only 5 clay points.*need at least 10") as e:
        perceive(Capture(pts, cols))
    assert "field 'capture'" in str(e.value)


def test_perception_small_clusters_are_padded_to_exact_size(rng):
    particles = balls_particles([(2, 2, 0)], 300, rng)
    cfg = PerceptionConfig(color_rule="none", outlier_neighbors=0)
    p = perceive(Capture(particles, np.zeros_like(particles)), config=cfg)
    assert p.clusters.shape == (10, 256, 3)
    for i in range(10):
        members = p.clay[p.labels == i]
        assert len(members) < 256
        d = nearest_distances(p.clusters[i], members)
        assert (d[: len(members)] < 1e-7).all() and d.max() < 1e-3  # originals first, then jittered copies
        assert nearest_distances(members, p.clusters[i]).max() < 1e-7  # every member is present


def test_perception_colour_rules(rng):
    cols = rng.uniform(size=(500, 3))
    ref = np.array([colorsys.rgb_to_hsv(*c) for c in cols])
    np.testing.assert_allclose(rgb_to_hsv(cols), ref, atol=1e-12)
    clay, table, tray = [0.8, 0.45, 0.26], [0.78, 0.78, 0.76], [0.2, 0.35, 0.7]
    c = np.array([clay, table, tray, [0.4, 0.22, 0.13]])
    assert color_mask(c, PerceptionConfig()).tolist() == [True, False, False, True]
    assert color_mask(c, PerceptionConfig(color_rule="reference")).tolist() == [True, False, False, False]
    assert color_mask(c, PerceptionConfig(color_rule="none")).all()
    with pytest.raises(InputError, match="Available: hsv, reference, none"):
        color_mask(c, PerceptionConfig(color_rule="sam"))


def test_perception_outlier_mask_matches_open3d(rng):
    pts = np.concatenate([rng.normal(size=(2000, 3)) * 0.01, rng.uniform(-0.05, 0.05, (30, 3))])
    ours = statistical_outlier_mask(pts, 16, 2.0)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    _, keep = pcd.remove_statistical_outlier(nb_neighbors=16, std_ratio=2.0)
    theirs = np.zeros(len(pts), dtype=bool)
    theirs[np.asarray(keep)] = True
    assert (ours != theirs).sum() <= 2  # boundary ties only
    assert not ours[2000:].any() or ours[2000:].mean() < 0.2


def test_perception_text_for_the_llm(perceived):
    text = clusters_to_text(perceived.clusters_llm)
    lines = text.splitlines()
    assert len(lines) == 11 and "mm" in lines[0]
    assert text.count("point at (") == 500
    assert lines[1].startswith("cluster 0: point at (")
    back = text_to_clusters(text)
    np.testing.assert_allclose(back, perceived.clusters_llm, atol=0.05e-3 + 1e-9)
    for units in ("m", "cm"):
        text_u = clusters_to_text(perceived.clusters_llm, units=units)
        np.testing.assert_allclose(text_to_clusters(text_u, units=units), perceived.clusters_llm, atol=0.5e-4 + 1e-9)
    assert len(text) < 500 * 30  # compact: under 30 characters a point
    with pytest.raises(ValueError, match="units"):
        clusters_to_text(perceived.clusters_llm, units="km")


def test_perception_file_ply_and_pcd_go_through_the_same_path(scene, perceived, tmp_path):
    _, capture = scene
    ply = tmp_path / "cap.ply"
    write_ply(ply, capture.points, capture.colors)
    pcd_path = tmp_path / "cap.pcd"
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(capture.points.astype(np.float64)))
    pcd.colors = o3d.utility.Vector3dVector(capture.colors.astype(np.float64))
    o3d.io.write_point_cloud(str(pcd_path), pcd)
    for path in (ply, pcd_path):
        p = perceive_file(path, seed=3)
        assert p.clusters.shape == (10, 256, 3)
        assert abs(len(p.clay) - len(perceived.clay)) <= 0.01 * len(perceived.clay)  # colours quantised to 8 bits
        assert chamfer(p.clay, perceived.clay) < 2e-4
    bare = tmp_path / "bare.ply"
    write_ply(bare, capture.points)
    with pytest.raises(InputError, match="no colours"):
        perceive_file(bare)
    with pytest.raises(InputError, match="not found"):
        perceive_file(tmp_path / "missing.ply")
    with pytest.raises(InputError, match="unsupported"):
        (tmp_path / "cap.xyz").write_text("0 0 0\n")
        perceive_file(tmp_path / "cap.xyz")


def test_perception_previous_falls_back_to_fresh_clustering_when_warm_start_is_worse(scene, perceived):
    particles, _ = scene
    rng = np.random.default_rng(9)
    cap2 = synthetic_capture(particles, rng)
    fresh = perceive(cap2, seed=4)
    never_warm = perceive(cap2, seed=4, previous=perceived, config=PerceptionConfig(warm_start_slack=-1.0))
    np.testing.assert_array_equal(never_warm.clusters, fresh.clusters)
    # regions matched one-to-one by centroid distance (a fresh k-means may split a layer differently,
    # so not every region has a close partner): the matching is the cheapest one-to-one assignment
    fp = never_warm.from_previous
    assert sorted(fp.tolist()) == list(range(10))
    dist = np.linalg.norm(never_warm.centroids[fp] - perceived.centroids, axis=1)
    assert (dist < 0.006).sum() >= 7
    cost = np.linalg.norm(perceived.centroids[:, None] - never_warm.centroids[None], axis=2)
    for _ in range(20):  # no random permutation is cheaper
        assert cost[np.arange(10), rng.permutation(10)].sum() >= dist.sum() - 1e-9
    with pytest.raises(InputError, match="previous"):
        perceive(cap2, previous=np.zeros((4, 3)))
