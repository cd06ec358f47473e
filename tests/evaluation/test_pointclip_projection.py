"""PointCLIP-v2's realistic projection: agreement with depth maps made by the reference code
(tests/evaluation/data/pointclip_reference/README.txt), its parameters, shapes, invariances, and scoring
(the reference's view weighting and prompt handling) with a tiny CLIP built from a config with random weights."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from evaluation.pointclip import (REFERENCE_VIEW_WEIGHTS, PointClipConfig, PointClipScorer, ProjectionConfig,
                                  cloud_grid, gaussian_kernel, grids_to_maps, map_size, maps_to_pixels, project,
                                  view_rotations, view_weights)
from evaluation.synthetic import ellipsoid
from pipeline.common.errors import InputError

torch = pytest.importorskip("torch")

REFERENCE = Path(__file__).parent / "data" / "pointclip_reference" / "reference.npz"
SIDE_VIEWS = tuple(range(8))  # cameras 20 degrees above the horizon: image rows are mostly world height


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE) as d:
        return {k: d[k] for k in d.files}


def _box(rng, n, size):
    return (rng.uniform(-0.5, 0.5, size=(n, 3)) * np.asarray(size)).astype(np.float32)


def _occupied_rows_cols(img, background=1.0):
    mask = img < background - 1e-6
    rows, cols = np.nonzero(mask.any(1))[0], np.nonzero(mask.any(0))[0]
    return rows.max() - rows.min() + 1, cols.max() - cols.min() + 1


@pytest.mark.parametrize("name", ["a", "b"])
def test_pointclip_depth_maps_match_the_reference_code(reference, name):
    """Realistic_Projection().get_img of PointCLIP_V2@0b5aee8 on fixed clouds (README.txt): same maps."""
    clouds, want = reference[f"clouds_{name}"], reference[f"maps_{name}"]
    cfg = ProjectionConfig(resolution=int(reference[f"resolution_{name}"]), up_axis="y")
    got = project(list(clouds), cfg).numpy()
    assert got.shape == want.shape == (len(clouds), 10, map_size(cfg), map_size(cfg))
    assert float(np.abs(got - want).max()) < 1e-5
    # one cloud at a time gives the same maps as the reference's batch
    np.testing.assert_allclose(project([clouds[-1]], cfg)[0].numpy(), want[-1], atol=1e-5, rtol=0)


def test_pointclip_z_up_clouds_are_turned_into_the_reference_frame(reference):
    """DESIGN.md's z-up world goes to the reference's y-up frame by (x, y, z) -> (x, z, -y)."""
    ref_clouds = reference["clouds_b"]
    ours = np.stack([ref_clouds[..., 0], -ref_clouds[..., 2], ref_clouds[..., 1]], -1)  # the inverse map
    got = project(list(ours), ProjectionConfig(resolution=int(reference["resolution_b"]))).numpy()
    assert float(np.abs(got - reference["maps_b"]).max()) < 1e-5


def test_pointclip_defaults_are_the_reference_params():
    """mv_utils_zs.py:9-12 `params` (and the 10 views of :139-164), field by field."""
    cfg = ProjectionConfig()
    params = {'maxpoolz': 1, 'maxpoolxy': 7, 'maxpoolpadz': 0, 'maxpoolpadxy': 2, 'convz': 1, 'convxy': 3,
              'convsigmaxy': 3, 'convsigmaz': 1, 'convpadz': 0, 'convpadxy': 1, 'depth_bias': 0.2,
              'obj_ratio': 0.8, 'bg_clr': 0.0, 'resolution': 112, 'depth': 8}
    ours = {'maxpoolz': cfg.densify_z, 'maxpoolxy': cfg.densify, 'maxpoolpadz': cfg.densify_z // 2,
            'maxpoolpadxy': cfg.densify_pad, 'convz': cfg.smooth_z, 'convxy': cfg.smooth_xy,
            'convsigmaxy': cfg.smooth_sigma, 'convsigmaz': cfg.smooth_sigma_z, 'convpadz': cfg.smooth_z // 2,
            'convpadxy': cfg.smooth_xy // 2, 'depth_bias': cfg.depth_bias, 'obj_ratio': cfg.obj_ratio,
            'bg_clr': cfg.background, 'resolution': cfg.resolution, 'depth': cfg.depth_bins}
    assert ours == params
    assert cfg.views == 10 and cfg.invert and map_size(cfg) == 110
    k = gaussian_kernel(cfg)
    assert k.shape == (1, 1, 1, 3, 3) and abs(float(k.sum()) - 1) < 1e-6
    # PointClipConfig: the published ModelNet40 / ViT-B/32 view weights, no CLIP normalisation, align_corners
    pc = PointClipConfig()
    assert view_weights(pc).tolist() == [0.75, 0.75, 0.75, 0.75, 0.25, 0.5, 0.5, 0.75, 0.5, 0.5]
    assert view_weights(dataclasses.replace(pc, projection=ProjectionConfig(views=4))).tolist() == [0.75] * 4
    assert not pc.clip_normalise and pc.align_corners
    assert all(len(w) == 10 for w in REFERENCE_VIEW_WEIGHTS.values())


def test_pointclip_projection_shapes_and_range(rng):
    clouds = [_box(rng, 900, (0.03, 0.02, 0.01)), _box(rng, 2500, (0.02, 0.02, 0.05))]
    maps = project(clouds, ProjectionConfig(resolution=64))
    assert maps.shape == (2, 10, 62, 62) and maps.dtype == torch.float32
    assert float(maps.min()) >= 0.0 and float(maps.max()) <= 1.0
    # every view sees the object (its nearest surface is 0) and some white background
    flat = maps.flatten(2)
    assert bool((flat.min(2).values == 0.0).all()) and bool((flat.max(2).values == 1.0).all())
    assert project(clouds, ProjectionConfig(views=6, resolution=32)).shape == (2, 6, 30, 30)
    assert project([], ProjectionConfig(resolution=32)).shape == (0, 10, 30, 30)


def test_pointclip_view_rotations_are_proper_and_side_views_keep_z_up():
    r = view_rotations(10)
    np.testing.assert_allclose(np.einsum("vij,vkj->vik", r, r), np.broadcast_to(np.eye(3), (10, 3, 3)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-6)
    up = -r[:, 0]  # image up (rows count downwards) in world coordinates
    for v in SIDE_VIEWS:
        assert abs(up[v][2] - np.cos(np.pi / 9)) < 1e-6  # tilted 20 degrees
        assert abs(r[v][2][2] - np.sin(np.pi / 9)) < 1e-6  # camera 20 degrees above the horizon
    assert r[8][2][2] < -0.97 and r[9][2][2] > 0.97  # below and above, 12 degrees off the axis
    np.testing.assert_allclose(view_rotations(10, up_axis="y") @ np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]), r,
                               atol=1e-12)


def test_pointclip_translated_or_scaled_cloud_projects_the_same(rng):
    cloud = ellipsoid(3000, (0.02, 0.015, 0.03), rng)
    cfg = ProjectionConfig()
    base = project([cloud], cfg)[0]
    for moved in (cloud + np.float32([0.013, -0.021, 0.4]), cloud * np.float32(3.0), cloud * np.float32(0.37) - 5):
        other = project([moved], cfg)[0]
        differing = float((torch.abs(other - base) > 1e-4).float().mean())
        assert differing < 0.01, differing  # only voxel-boundary rounding may differ
    rotated = cloud[:, [1, 0, 2]]  # a different shape in x-y: its maps differ
    assert float(torch.abs(project([rotated], cfg)[0] - base).mean()) > 1e-3


def test_pointclip_taller_cloud_gives_taller_depth_map(rng):
    cfg = ProjectionConfig()
    short = project([_box(rng, 4000, (0.03, 0.03, 0.015))], cfg)[0].numpy()
    tall = project([_box(rng, 4000, (0.03, 0.03, 0.06))], cfg)[0].numpy()
    for v in SIDE_VIEWS:
        hs, ws = _occupied_rows_cols(short[v])
        ht, wt = _occupied_rows_cols(tall[v])
        assert ht / wt > 1.5 * hs / ws


def test_pointclip_projection_of_a_batch_equals_one_by_one(rng):
    clouds = [_box(rng, n, (0.02, 0.03, 0.01 * (i + 1))) for i, n in enumerate((300, 1200, 50))]
    cfg = ProjectionConfig(resolution=48)
    batch = project(clouds, cfg)
    for i, c in enumerate(clouds):
        assert torch.equal(batch[i], project([c], cfg)[0])


@pytest.mark.parametrize("kw", [dict(), dict(densify=5, densify_pad=1, densify_z=3, smooth_xy=5, smooth_z=3,
                                             smooth_sigma=1.5, smooth_sigma_z=0.7),
                                dict(densify=3, densify_pad=0, smooth_xy=1), dict(densify=1, densify_pad=0)])
def test_pointclip_densify_and_smooth_are_torch_maxpool3d_and_conv3d(kw, rng):
    """The fast window max and tap sums equal the reference's nn.MaxPool3d and nn.Conv3d (mv_utils_zs.py:25-37)."""
    import torch.nn.functional as F

    cfg = ProjectionConfig(resolution=40, **kw)
    grid = cloud_grid(_box(rng, 500, (0.02, 0.03, 0.01)), cfg)
    x = F.max_pool3d(grid.unsqueeze(1), (cfg.densify_z, cfg.densify, cfg.densify), stride=1,
                     padding=(cfg.densify_z // 2, cfg.densify_pad, cfg.densify_pad))
    x = F.conv3d(x, gaussian_kernel(cfg), torch.zeros(1), padding=(cfg.smooth_z // 2, cfg.smooth_xy // 2,
                                                                     cfg.smooth_xy // 2))
    img = torch.max(x, dim=2)[0][:, 0]
    want = 1 - img / img.amax((1, 2), keepdim=True)
    got = grids_to_maps(grid, cfg)
    assert got.shape == want.shape == (10, map_size(cfg), map_size(cfg))
    assert float((got - want).abs().max()) < 1e-6


def test_pointclip_densify_and_smooth_fill_gaps(rng):
    cloud = _box(rng, 300, (0.03, 0.03, 0.03))
    sparse = project([cloud], ProjectionConfig(densify=1, densify_pad=0, smooth_xy=1))[0]
    dense = project([cloud], ProjectionConfig())[0]
    assert float((dense < 1).float().mean()) > 2 * float((sparse < 1).float().mean())


def test_pointclip_degenerate_clouds_give_finite_maps():
    for cloud in (np.zeros((1, 3)), np.ones((40, 3)), np.array([[0, 0, 0], [1, 0, 0]], dtype=float)):
        maps = project([cloud], ProjectionConfig(resolution=32))
        assert bool(torch.isfinite(maps).all()) and float(maps.min()) == 0.0


def test_pointclip_bad_config_and_clouds_are_errors():
    for kw, match in ((dict(views=11), "views"), (dict(densify=4), "densify"), (dict(densify_pad=4), "densify_pad"),
                      (dict(depth_bins=2), "depth_bins"), (dict(up_axis="x"), "up_axis"),
                      (dict(smooth_sigma=0), "smooth_sigma"), (dict(resolution=2), "resolution")):
        with pytest.raises(InputError, match=match):
            project([np.zeros((5, 3))], ProjectionConfig(**kw))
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


def test_pointclip_pixels_are_the_references_resized_maps(tiny_clip, rng):
    """zeroshot.py:73-76: bilinear with align_corners=True to CLIP's input, 3 channels, no mean/std."""
    import torch.nn.functional as F

    clouds = [ellipsoid(400, (0.02, 0.01, 0.03), rng)]
    proj = ProjectionConfig(resolution=48)
    scorer = PointClipScorer(tiny_clip, PointClipConfig(proj))
    maps = project(clouds, proj)
    s = tiny_clip.bundle.image_size
    want = F.interpolate(maps.reshape(10, 1, 46, 46).repeat(1, 3, 1, 1), size=(s, s), mode="bilinear",
                         align_corners=True)
    assert torch.equal(scorer.pixels(clouds), want)
    b = tiny_clip.bundle
    normed = maps_to_pixels(maps, s, b.mean, b.std, normalise=True)
    m, sd = torch.tensor(b.mean)[None, :, None, None], torch.tensor(b.std)[None, :, None, None]
    torch.testing.assert_close(normed, (want - m) / sd)


def test_pointclip_logits_are_the_references_prompt_handling(tiny_clip, rng):
    """zeroshot.py:17-21, 55-56, 86-99: each prompt encoded once, its feature repeated over the views and
    normalised as one vector; per-view image features normalised and weighted; 100 * their dot product."""
    clouds = [ellipsoid(300, (0.02, 0.02, h), rng) for h in (0.01, 0.04)]
    prompts = ["column", "a depth map of a column", "This is a depth map of a flower in grayscale."]
    scorer = PointClipScorer(tiny_clip, PointClipConfig(ProjectionConfig(resolution=40)))
    V, model, tok = 10, tiny_clip.bundle.model, tiny_clip.bundle.tokenizer
    with torch.inference_mode():
        img = model.encode_image(scorer.pixels(clouds)).float()
        txt = model.encode_text(tok(prompts)).float()
    img = img / img.norm(dim=-1, keepdim=True)
    text_feat = txt.repeat(1, V)
    text_feat = text_feat / text_feat.norm(dim=-1, keepdim=True)
    w = torch.tensor([0.75, 0.75, 0.75, 0.75, 0.25, 0.5, 0.5, 0.75, 0.5, 0.5])
    image_feat_w = (img.reshape(-1, V, img.shape[1]) * w.reshape(1, -1, 1)).reshape(-1, V * img.shape[1])
    want = (100. * image_feat_w @ text_feat.t()).double().numpy()
    logits = scorer.logits(clouds, prompts)
    np.testing.assert_allclose(logits, want, atol=1e-3, rtol=1e-5)
    # the score is the same sum on the cosine scale: a positive multiple, so it ranks prompts the same way
    score = scorer.score(clouds, prompts)
    np.testing.assert_allclose(score, logits * np.sqrt(V) / (100 * float(w.sum())), atol=1e-6)
    assert (np.argsort(score, 1) == np.argsort(logits, 1)).all()
    assert scorer.logits([], prompts).shape == (0, 3) and scorer.score(clouds, []).shape == (2, 0)
