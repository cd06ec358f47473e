"""Symmetry augmentation: a turned or mirrored tuple is the same grasp on the same clay, moved rigidly."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pipeline.action_model.augment import Augmentation, augment_batch, rz_limit_of
from pipeline.action_model.grasp_data import local_width
from pipeline.action_model.train import ActionConfig, train_actions
from pipeline.action_model.checkpoint import read_checkpoint
from pipeline.world.base import denormalize_actions, normalize_actions
from repo_paths import TESTS_DATA

torch.set_num_threads(1)


def _scene(b: int = 6, n: int = 200, seed: int = 0):
    """Elongated clay blobs (B, N, 3) in metres, a squeezed copy, and grasps on them (B, 5) normalised."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(b, n, 3)) * np.array([0.02, 0.008, 0.01])
    ang = rng.uniform(-1, 1, size=b)
    centres = rng.uniform(-0.03, 0.03, size=(b, 1, 3)) + np.array([0, 0, 0.03])
    rot = np.stack([[[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]] for a in ang])
    state = np.einsum("bij,bnj->bni", rot, pts) + centres
    goal = state * np.array([0.95, 1.0, 1.05]) + 0.001
    grasps = np.stack([[c[0, 0] + 0.002, c[0, 1] - 0.001, c[0, 2], rng.uniform(-1.1, 1.1), 0.02] for c in centres])
    return (torch.as_tensor(state, dtype=torch.float32), torch.as_tensor(goal, dtype=torch.float32),
            torch.as_tensor(normalize_actions(grasps)))


@pytest.mark.parametrize("aug", [Augmentation(rotate=True), Augmentation(mirror=True),
                                 Augmentation(rotate=True, mirror=True)])
def test_augmented_grasp_squeezes_the_same_width_of_the_moved_clay(aug):
    state, goal, target = _scene()
    s2, g2, t2 = augment_batch(state, goal, target, aug, torch.Generator().manual_seed(3))
    a, a2 = denormalize_actions(target.numpy()), denormalize_actions(t2.numpy())
    for i in range(len(state)):
        w = local_width(state[i].numpy(), a[i, :3], a[i, 3])
        w2 = local_width(s2[i].numpy(), a2[i, :3], a2[i, 3])
        assert w2 == pytest.approx(w, abs=1e-5)
        # rigid: pairwise distances and heights kept, for both clouds
        for x, y in ((state, s2), (goal, g2)):
            d = (x[i, :, None] - x[i, None]).norm(dim=-1)
            assert torch.allclose(d, (y[i, :, None] - y[i, None]).norm(dim=-1), atol=1e-6)
            assert torch.equal(x[i, :, 2], y[i, :, 2])
    assert torch.equal(t2[:, 2], target[:, 2]) and torch.equal(t2[:, 4], target[:, 4])  # z and d stay


def test_turned_rz_stays_inside_the_datas_range_and_spreads_over_it():
    state, goal, target = _scene(b=400, n=20)
    target[:, 3] = torch.linspace(-0.8, 0.8, 400)
    _, _, t2 = augment_batch(state, goal, target, Augmentation(rotate=True, rz_limit=0.8), torch.Generator().manual_seed(0))
    assert t2[:, 3].abs().max() <= 0.8 + 1e-6
    assert t2[:, 3].std() > 0.4  # uniform on [-0.8, 0.8] has std 0.46
    assert rz_limit_of(target.numpy()) == pytest.approx(0.8)


def test_flow_channels_turn_as_vectors_and_framed_inputs_turn_about_the_origin():
    state, goal, target = _scene(b=4, n=50)
    flow = goal - state
    s6, g6 = torch.cat([state, flow], -1), torch.cat([goal, flow], -1)  # the flow representation's layout
    s2, g2, _ = augment_batch(s6, g6, target, Augmentation(rotate=True, mirror=True), torch.Generator().manual_seed(1))
    assert torch.allclose(s2[..., :3] + s2[..., 3:], g2[..., :3], atol=1e-6)  # goal = state + flow still
    assert torch.allclose(s2[..., 3:].norm(dim=-1), flow.norm(dim=-1), atol=1e-6)
    framed_target = target.clone()
    framed_target[:, :2] = 0.0  # grasp at the anchor
    s3, _, t3 = augment_batch(state, goal, framed_target, Augmentation(rotate=True), torch.Generator().manual_seed(2),
                              framed=True)
    assert torch.allclose(t3[:, :2], torch.zeros(4, 2), atol=1e-7)  # the origin is the pivot
    assert torch.allclose(s3[..., :2].norm(dim=-1), state[..., :2].norm(dim=-1), atol=1e-6)


def test_off_is_the_identity():
    state, goal, target = _scene(b=2)
    out = augment_batch(state, goal, target, Augmentation(), torch.Generator())
    assert all(o is x for o, x in zip(out, (state, goal, target)))


def test_augmented_training_is_deterministic_and_keeps_a_frozen_embedding(tmp_path):
    from pipeline.action_model.train import PretrainConfig, pretrain

    sample = str(TESTS_DATA / "action_sample")
    pre = pretrain(PretrainConfig(data=sample), tmp_path / "pre", debug=True, progress=False)
    cfg = ActionConfig(data=sample, mode="frozen", pretrained=str(pre), augment_rotate=True, augment_mirror=True)
    a = read_checkpoint(train_actions(cfg, tmp_path / "a", debug=True, progress=False))
    b = read_checkpoint(train_actions(cfg, tmp_path / "b", debug=True, progress=False))
    assert all(torch.equal(a["state_dict"][k], v) for k, v in b["state_dict"].items())
    emb = read_checkpoint(pre)["state_dict"]
    assert all(torch.equal(a["state_dict"][k], v) for k, v in emb.items() if k.startswith("embedding."))
    assert a["config"]["augment_rotate"] is True
