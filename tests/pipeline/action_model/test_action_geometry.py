"""The action head's geometric options: extent profiles, the swept extent, d as a fraction of it."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from pipeline.action_model.geometry import (extent_profile, grasp_point_metres, profile_dim, profile_features,
                                            relative_fingertip_distance, swept_extent)
from pipeline.action_model.model import ModelConfig, create_model, model_config
from pipeline.action_model.representation import model_config_for
from pipeline.world.base import ACTION_BOUNDS, Grasp, normalize_positions

torch.set_num_threads(1)

TINY = ModelConfig(n_points=64, local_dim=8, global_dim=24, attn_dim=8, attn_heads=2, latent_dim=6,
                   proj_hidden=12, action_hidden=(10,), distance_hidden=7)


def _ball(centre=(0.01, 0.0, 0.008), radius=0.008, n=256, seed=0, squash_x=1.0):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 0] *= squash_x
    return torch.tensor(v * radius + np.asarray(centre), dtype=torch.float32)


def test_extent_profile_sees_the_direction_a_squeeze_narrowed():
    ball, squeezed = _ball()[None], _ball(squash_x=0.6)[None]
    ws, wg = extent_profile(ball, 12)[0], extent_profile(squeezed, 12)[0]
    assert torch.allclose(ws, torch.full_like(ws, 0.016), atol=0.0008)  # a 16 mm ball is 16 mm every way
    loss = ws - wg
    # direction k is at -90 + 15 k degrees: x (0 degrees) is k = 6, where the width fell most (6.4 mm)
    assert int(loss.argmax()) == 6 and float(loss[6]) == pytest.approx(0.0064, abs=0.0005)
    assert float(loss[0]) == pytest.approx(0.0, abs=0.0005)  # along y: unchanged


def test_profile_features_layout():
    s, g = _ball()[None], _ball(squash_x=0.6)[None]
    f = profile_features(s, g, 4, 20.0)
    assert f.shape == (1, profile_dim(4)) == (1, 14)
    np.testing.assert_allclose(f[0, 8:12], f[0, :4] - f[0, 4:8], atol=1e-6)
    assert float(f[0, 12]) == pytest.approx(0.016 * 20, abs=0.02)  # the state's height in model units
    assert profile_dim(0) == 0
    with pytest.raises(ValueError):
        profile_dim(-1)


def test_swept_extent_is_the_clay_between_the_plates():
    # two balls side by side along x, 16 mm apart: closing along x at the first sweeps both, along y one
    clay = torch.cat([_ball((0.0, 0.0, 0.008)), _ball((0.016, 0.0, 0.008), seed=1)])[None].repeat(2, 1, 1)
    point = torch.tensor([[0.0, 0.0, 0.008]] * 2)
    ext = swept_extent(clay, point, torch.tensor([0.0, math.pi / 2]))
    assert float(ext[0]) == pytest.approx(0.032, abs=0.001)
    assert float(ext[1]) == pytest.approx(0.016, abs=0.001)
    # a point far above the clay sweeps nothing: the cloud's whole extent along the axis
    far = swept_extent(clay[:1], torch.tensor([[0.0, 0.0, 0.06]]), torch.tensor([0.0]))
    assert float(far[0]) == pytest.approx(0.032, abs=0.001)


def test_the_swept_slab_is_the_grasp_checks_and_the_simulators_gripper():
    """The model's swept extent and the pipeline's grasp check read the same plates: the simulator's."""
    from pipeline.action_model import geometry
    from pipeline.subgoal import grasp_check
    from pipeline.world.config import GripperConfig

    g = GripperConfig()
    assert (2 * geometry.PLATE_HALF_WIDTH, 2 * geometry.PLATE_HALF_HEIGHT) == grasp_check.PLATE \
        == (g.plate_width, g.plate_height)
    assert 2 * geometry.OPEN_HALF == grasp_check.OPEN_WIDTH == g.open_width


def test_relative_d_is_a_fraction_of_the_swept_extent():
    ball = _ball()[None].repeat(3, 1, 1)
    xyz = torch.tensor(normalize_positions(np.array([[0.01, 0.0, 0.008]] * 3)))
    raw = torch.tensor([-50.0, 0.0, 50.0])  # the fraction at its bounds and in the middle
    d_n = relative_fingertip_distance(raw, xyz, torch.zeros(3), ball, (0.3, 1.3), framed=False)
    lo, hi = ACTION_BOUNDS["d"]
    d = lo + (d_n + 1) * (hi - lo) / 2
    np.testing.assert_allclose(d.numpy(), [0.3 * 0.016, 0.8 * 0.016, 1.3 * 0.016], atol=0.0006)
    with pytest.raises(ValueError):
        relative_fingertip_distance(raw, xyz, torch.zeros(3), ball, (0.5, 0.5), framed=False)


def test_framed_points_are_offsets_from_the_anchor():
    half = torch.tensor([(ACTION_BOUNDS[k][1] - ACTION_BOUNDS[k][0]) / 2 for k in ("x", "y", "z")])
    xyz = torch.tensor([[0.5, -0.25, 0.1]])
    np.testing.assert_allclose(grasp_point_metres(xyz, framed=True)[0].numpy(), (xyz[0] * half).numpy(), rtol=1e-6)
    world = np.array([[0.02, -0.01, 0.03]], np.float32)
    back = grasp_point_metres(torch.tensor(normalize_positions(world)), framed=False)
    np.testing.assert_allclose(back.numpy(), world, atol=1e-6)
    assert model_config_for(TINY, "context").framed and not model_config_for(TINY, "cluster").framed


def test_a_model_with_both_options_predicts_a_squeeze_of_its_cluster():
    cfg = replace(TINY, width_profile=6, d_relative=True, centre=True)
    torch.manual_seed(0)
    m = create_model(cfg).eval()
    s = torch.stack([_ball(seed=i) for i in range(3)])
    g = torch.stack([_ball(seed=i, squash_x=0.7) for i in range(3)])
    out = m(s, g)
    assert out.shape == (3, 5) and bool((out.abs() <= 1).all())
    for a, cloud in zip(out.detach().numpy(), s):
        grasp = Grasp.from_normalized(a)
        width = float(swept_extent(cloud[None], torch.tensor([[grasp.x, grasp.y, grasp.z]]),
                                   torch.tensor([grasp.rz]))[0])
        assert 0.3 * width - 1e-4 <= grasp.d <= 1.3 * width + 1e-4
    with pytest.raises(ValueError):  # the head needs the clouds
        m.action_from_latent(m.embed(s, g)[0], m.anchor(s))
    # gradients reach the action head, and the fraction's gradient exists (the extent has none)
    m.train()
    loss = m(s, g).pow(2).sum()
    loss.backward()
    assert all(p.grad is not None for p in m.action_head.parameters())


def test_the_packaged_profile_architecture():
    cfg = model_config("dm-profile")
    assert cfg.width_profile == 12 and cfg.d_relative and cfg.centre
    assert not model_config("dm-small").width_profile and not model_config("dm-small").d_relative


# --- training and using a model with the geometric head ---------------------------------------------

def _tiny_profile_json(tmp_path, **extra) -> str:
    import json

    from pipeline.action_model.model import config_dict

    cfg = replace(model_config("dm-tiny"), width_profile=4, d_relative=True, centre=True, **extra)
    path = tmp_path / "dm-tiny-profile.json"
    path.write_text(json.dumps(config_dict(cfg)))
    return str(path)


def _grasp_extents(grasps, clouds):
    """The swept extent (m) of each world-frame grasp in its cloud (N, 3)."""
    return np.array([float(swept_extent(torch.tensor(c, dtype=torch.float32)[None],
                                        torch.tensor([[g.x, g.y, g.z]], dtype=torch.float32),
                                        torch.tensor([g.rz], dtype=torch.float32))[0]) for g, c in zip(grasps, clouds)])


def test_frozen_training_with_the_geometric_head_and_the_pipeline_predictor(tmp_path):
    from pipeline.action_model.checkpoint import read_checkpoint
    from pipeline.action_model.grasp_data import load_dataset
    from pipeline.action_model.policy import GraspPredictor
    from pipeline.action_model.train import ActionConfig, PretrainConfig, pretrain, train_actions
    from repo_paths import TESTS_DATA

    sample = str(TESTS_DATA / "action_sample")
    arch = _tiny_profile_json(tmp_path)
    small = dict(epochs=2, max_steps_per_epoch=2, batch_size=4)
    pre = pretrain(PretrainConfig(data=sample, model=arch, n_pairs=24, n_base=4, **small), tmp_path / "pre",
                   progress=False)
    best = train_actions(ActionConfig(data=sample, mode="frozen", pretrained=str(pre), **small), tmp_path / "fz",
                         progress=False)
    blob = read_checkpoint(best)
    assert blob["model_config"]["width_profile"] == 4 and blob["model_config"]["d_relative"] is True
    pre_sd = read_checkpoint(pre)["state_dict"]
    assert all(torch.equal(blob["state_dict"][k], v) for k, v in pre_sd.items() if k.startswith("embedding."))
    ds = load_dataset(sample)
    grasps = GraspPredictor.from_checkpoint(best).predict_grasps(ds.state_clusters, ds.next_clusters, ds.selected)
    clusters = [ds.state_clusters[i, ds.selected[i]] for i in range(len(ds))]
    ext = _grasp_extents(grasps, clusters)
    d = np.array([g.d for g in grasps])
    lo, hi = ACTION_BOUNDS["d"]
    # every predicted grasp closes to 0.3-1.3 of the selected cluster's swept extent (or the d bounds)
    assert np.all((d >= np.minimum(0.3 * ext, hi) - 2e-4) & (d <= np.maximum(1.3 * ext, lo) + 2e-4))


def test_a_framed_model_measures_the_swept_clay_at_the_world_grasp(tmp_path):
    from pipeline.action_model.grasp_data import load_dataset
    from pipeline.action_model.policy import GraspPredictor
    from pipeline.action_model.train import ActionConfig, train_actions
    from repo_paths import TESTS_DATA

    sample = str(TESTS_DATA / "action_sample")
    arch = _tiny_profile_json(tmp_path)
    best = train_actions(ActionConfig(data=sample, representation="context", mode="end_to_end", model=arch,
                                      epochs=2, max_steps_per_epoch=2, batch_size=4), tmp_path / "ctx",
                         progress=False)
    ds = load_dataset(sample)
    grasps = GraspPredictor.from_checkpoint(best).predict_grasps(ds.state_clusters, ds.next_clusters, ds.selected)
    # the whole clay (as the context input samples it) in the world frame: the extent is the same there
    from pipeline.action_model.representation import subsample

    clay = [subsample(s.reshape(-1, 3), 32) for s in ds.state_clusters]
    ext = _grasp_extents(grasps, clay)
    d = np.array([g.d for g in grasps])
    lo, hi = ACTION_BOUNDS["d"]
    assert np.all((d >= np.minimum(0.3 * ext, hi) - 2e-4) & (d <= np.maximum(1.3 * ext, lo) + 2e-4))


def test_the_double_angle_head_decodes_rz_from_its_pair():
    cfg = replace(TINY, rz_double_angle=True)
    m = create_model(cfg).eval()
    last = m.action_head[-1]
    assert last.out_features == 6
    with torch.no_grad():  # a head that outputs only its bias: (cos 2a, sin 2a) at a = 50 degrees
        last.weight.zero_()
        a = math.radians(50.0)
        last.bias.copy_(torch.tensor([0.0, 0.0, 0.0, math.cos(2 * a), math.sin(2 * a), 0.3]))
    s = _ball()[None]
    out = m(s, s)[0].detach()
    assert float(Grasp.from_normalized(out.numpy()).rz) == pytest.approx(a, abs=1e-5)
    assert float(out[4]) == pytest.approx(math.tanh(0.3), abs=1e-6)  # d as in the plain head
