"""Perception's building blocks: farthest point sampling, padding, and k-means against references."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.cluster import KMeans

from pipeline.geometry.distances import nearest_distances
from pipeline.geometry.sampling import farthest_point_sampling, farthest_point_sampling_reference, resample_to
from pipeline.perception.cluster import kmeans, kmeans_plusplus, lloyd


@pytest.mark.parametrize("p,n", [(1, 1), (40, 7), (200, 30), (60, 60)])
def test_perception_fps_matches_reference(rng, p, n):
    pts = rng.normal(size=(p, 3))
    for start in (None, p // 2):
        np.testing.assert_array_equal(farthest_point_sampling(pts, n, start=start),
                                      farthest_point_sampling_reference(pts, n, start=start))


def test_perception_fps_prefix_and_coverage(rng):
    pts = rng.uniform(size=(2000, 3))
    idx = farthest_point_sampling(pts, 256, start=0)
    assert len(set(idx.tolist())) == 256
    np.testing.assert_array_equal(farthest_point_sampling(pts, 50, start=0), idx[:50])
    # FPS covers the cube more evenly than a random subset: smaller worst-case gap
    random = rng.choice(2000, 256, replace=False)
    assert nearest_distances(pts, pts[idx]).max() < nearest_distances(pts, pts[random]).max()
    with pytest.raises(ValueError, match="1..2000"):
        farthest_point_sampling(pts, 2001)


def test_perception_resample_pads_small_clusters_with_jitter(rng):
    pts = rng.normal(size=(30, 3)) * 0.01
    out = resample_to(pts, 256, np.random.default_rng(1))
    assert out.shape == (256, 3) and out.dtype == np.float32
    assert nearest_distances(pts, out).max() < 1e-6  # every original point is kept
    d = nearest_distances(out[30:], pts)
    assert d.max() < 6e-4 and d.mean() > 1e-5  # copies, moved by ~0.1 mm jitter
    np.testing.assert_array_equal(out, resample_to(pts, 256, np.random.default_rng(1)))


def test_cluster_kmeans_matches_sklearn_inertia(rng):
    centres = rng.uniform(-0.03, 0.03, (10, 3))
    pts = np.concatenate([c + rng.normal(size=(200, 3)) * 0.004 for c in centres])
    c, labels = kmeans(pts, 10, np.random.default_rng(0), n_init=4)
    ours = ((pts - c[labels]) ** 2).sum()
    sk = KMeans(10, n_init=4, random_state=0).fit(pts)
    assert ours <= sk.inertia_ * 1.01
    # a Lloyd fixed point: each centre is its members' mean, each point is nearest its centre
    for i in range(10):
        np.testing.assert_allclose(c[i], pts[labels == i].mean(0), atol=1e-12)
    d = ((pts[:, None, :] - c[None]) ** 2).sum(-1)
    assert (d[np.arange(len(pts)), labels] <= d.min(1) + 1e-15).all()
    c2, l2 = kmeans(pts, 10, np.random.default_rng(0), n_init=4)
    np.testing.assert_array_equal(l2, labels)


def test_cluster_kmeans_keeps_every_cluster_nonempty(rng):
    pts = np.concatenate([np.zeros((50, 3)), rng.normal(size=(12, 3))])
    init = np.concatenate([np.full((5, 3), 10.0), rng.normal(size=(5, 3))])  # 5 centres far from everything
    c, labels, _ = lloyd(pts, init)
    assert np.isfinite(c).all()
    assert set(np.unique(labels)) == set(range(10))
    seeds = kmeans_plusplus(pts, 10, np.random.default_rng(0))
    assert seeds.shape == (10, 3)
    with pytest.raises(ValueError, match="at least k=10"):
        kmeans(pts[:5], 10, rng)
