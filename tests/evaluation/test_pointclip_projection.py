"""PointCLIP-v2's realistic projection: shapes, invariances, the reference loop, and scoring with a
tiny CLIP built from a config with random weights."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.pointclip import (PointClipConfig, PointClipScorer, ProjectionConfig, project, reference_project,
                                  view_rotations)
from evaluation.synthetic import ellipsoid
from pipeline.common.errors import InputError

torch = pytest.importorskip("torch")

SIDE_VIEWS = (0, 1, 2, 3)  # camera on the horizon: image rows are world height


def _box(rng, n, size):
    return (rng.uniform(-0.5, 0.5, size=(n, 3)) * np.asarray(size)).astype(np.float32)


def _occupied_rows_cols(img, background=1.0):
    mask = img < background - 1e-6
    rows, cols = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
    return rows.max() - rows.min() + 1, cols.max() - cols.min() + 1


def test_pointclip_projection_shapes_and_range(rng):
    clouds = [_box(rng, 900, (0.03, 0.02, 0.01)), _box(rng, 2500, (0.02, 0.02, 0.05))]
    maps = project(clouds, ProjectionConfig(resolution=64))
    assert maps.shape == (2, 10, 64, 64) and maps.dtype == torch.float32
    assert float(maps.min()) >= 0.0 and float(maps.max()) <= 1.0
    # every view sees the object (some pixels darker than the white background) and some background
    flat = maps.flatten(2)
    assert bool((flat.min(2).values < 0.5).all()) and bool((flat.max(2).values == 1.0).all())
    assert project(clouds, ProjectionConfig(views=6, resolution=32)).shape == (2, 6, 32, 32)


def test_pointclip_view_rotations_are_proper_and_side_views_keep_z_up():
    r = view_rotations(10)
    np.testing.assert_allclose(np.einsum("vij,vkj->vik", r, r), np.broadcast_to(np.eye(3), (10, 3, 3)), atol=1e-12)
    for v in SIDE_VIEWS:
        np.testing.assert_allclose(r[v][1], [0, 0, 1], atol=1e-12)  # image up is world +z


def test_pointclip_translated_or_scaled_cloud_projects_the_same(rng):
    cloud = ellipsoid(3000, (0.02, 0.015, 0.03), rng)
    cfg = ProjectionConfig()
    base = project([cloud], cfg)[0]
    for moved in (cloud + np.float32([0.013, -0.021, 0.4]), cloud * np.float32(3.0), cloud * np.float32(0.37) - 5):
        other = project([moved], cfg)[0]
        differing = float((torch.abs(other - base) > 1e-4).float().mean())
        assert differing < 0.002, differing  # only voxel-boundary rounding may differ
    rotated = cloud[:, [1, 0, 2]]  # a different shape in x-y: its maps differ
    assert float(torch.abs(project([rotated], cfg)[0] - base).mean()) > 1e-3


def test_pointclip_taller_cloud_gives_taller_depth_map(rng):
    cfg = ProjectionConfig(resolution=112)
    short = project([_box(rng, 4000, (0.03, 0.03, 0.015))], cfg)[0].numpy()
    tall = project([_box(rng, 4000, (0.03, 0.03, 0.06))], cfg)[0].numpy()
    for v in SIDE_VIEWS:
        hs, ws = _occupied_rows_cols(short[v])
        ht, wt = _occupied_rows_cols(tall[v])
        assert ht / wt > 2 * hs / ws
        assert ht > hs


@pytest.mark.parametrize("n,res,bins,views", [(1, 8, 1, 1), (50, 16, 4, 3), (700, 40, 8, 10)])
def test_pointclip_projection_matches_reference_loop(n, res, bins, views):
    rng = np.random.default_rng(n)
    cloud = rng.normal(size=(n, 3)).astype(np.float32) * np.float32([1, 2, 0.5])
    cfg = ProjectionConfig(views=views, resolution=res, depth_bins=bins, densify=1, smooth_xy=1)
    fast = project([cloud], cfg)[0].numpy()
    np.testing.assert_allclose(fast, reference_project(cloud, cfg), atol=1e-5)


def test_pointclip_projection_of_a_batch_equals_one_by_one(rng):
    clouds = [_box(rng, n, (0.02, 0.03, 0.01 * (i + 1))) for i, n in enumerate((300, 1200, 50))]
    cfg = ProjectionConfig(resolution=48)
    batch = project(clouds, cfg)
    for i, c in enumerate(clouds):
        assert torch.equal(batch[i], project([c], cfg)[0])


def test_pointclip_densify_and_smooth_fill_gaps(rng):
    cloud = _box(rng, 300, (0.03, 0.03, 0.03))
    sparse = project([cloud], ProjectionConfig(densify=1, smooth_xy=1))[0]
    dense = project([cloud], ProjectionConfig())[0]
    assert float((dense < 1).float().mean()) > 2 * float((sparse < 1).float().mean())


def test_pointclip_bad_config_and_clouds_are_errors():
    with pytest.raises(InputError, match="views"):
        project([np.zeros((5, 3))], ProjectionConfig(views=11))
    with pytest.raises(InputError, match="densify"):
        project([np.zeros((5, 3))], ProjectionConfig(densify=4))
    with pytest.raises(ValueError, match=r"cloud 0 must be \(N, 3\)"):
        project([np.zeros((5, 2))])


@pytest.fixture(scope="module")
def tiny_clip():
    from evaluation.clip_models import load_clip, preset
    from evaluation.clip_score import ClipScorer

    return ClipScorer(load_clip(preset("tiny-random", batch_size=7)))


def test_pointclip_tiny_clip_random_weights_view_weighted_mean(tiny_clip, rng):
    clouds = [ellipsoid(300, (0.02, 0.02, h), rng) for h in (0.01, 0.03, 0.05)]
    texts = ["column", "a clay flower"]
    weights = (3, 1, 1, 1, 0.5, 0.5, 0.5, 0.5, 0, 2)
    scorer = PointClipScorer(tiny_clip, PointClipConfig(ProjectionConfig(resolution=32, depth_bins=4),
                                                        view_weights=weights))
    per_view = scorer.view_scores(clouds, texts)
    assert per_view.shape == (3, 10, 2)
    w = np.asarray(weights, dtype=float)
    np.testing.assert_allclose(scorer.score(clouds, texts), np.einsum("bvt,v->bt", per_view, w / w.sum()), atol=1e-9)
    # batch of clouds (encoder batches of 7 maps) equals one cloud at a time
    singles = np.concatenate([scorer.score([c], texts) for c in clouds])
    np.testing.assert_allclose(scorer.score(clouds, texts), singles, atol=1e-5)
    with pytest.raises(InputError, match="view_weights"):
        PointClipScorer(tiny_clip, PointClipConfig(view_weights=(1, 2)))
