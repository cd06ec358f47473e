"""The direct action model: tensor shapes, freezing, a training step, checkpoint round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.action_model.checkpoint import load_checkpoint, save_checkpoint
from pipeline.action_model.model import ModelConfig, create_model, list_models, model_config
from pipeline.action_model.pointnet import PointNetEncoder
from pipeline.common.errors import InputError

torch.set_num_threads(1)

TINY = ModelConfig(n_points=16, local_dim=8, global_dim=24, attn_dim=8, attn_heads=2, latent_dim=6,
                   proj_hidden=12, action_hidden=(10,), distance_hidden=7)


def _clouds(b=4, n=16, c=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, n, c, generator=g) * 0.01, torch.randn(b, n, c, generator=g) * 0.01


def test_every_tensor_shape_through_the_model():
    m = create_model(TINY).eval()
    s, g = _clouds()
    fs, fg, reg = m.embedding.point_features(s, g)
    assert fs.shape == fg.shape == (4, 16, 8 + 24)  # N x (local + global): N x 1088 at full size
    enc = m.embedding.state_net
    feats, ft = enc(s)
    assert feats.shape == (4, 16, 32) and ft.shape == (4, 8, 8)
    # the global half of the features is the same for every point (the max-pooled feature, repeated)
    assert torch.allclose(feats[:, 0, 8:], feats[:, 5, 8:])
    hs, hg = m.embedding.cross(m.embedding.pre(fs), m.embedding.pre(fg))
    assert hs.shape == hg.shape == (4, 16, 8)
    z, reg = m.embed(s, g)
    assert z.shape == (4, 6) and reg.ndim == 0
    d, _ = m.predict_distance(s, g)
    assert d.shape == (4,)
    a = m(s, g)
    assert a.shape == (4, 5) and a.dtype == torch.float32
    assert (a.abs() <= 1).all()


def test_paper_widths_give_1088_features():
    enc = PointNetEncoder(3, 64, 1024)
    assert enc.out_dim == 1088
    cfg = model_config("dm-paper")
    assert cfg.local_dim + cfg.global_dim == 1088 == cfg.attn_dim


def test_shared_and_separate_branches():
    shared = create_model(TINY)
    assert shared.embedding.state_net is shared.embedding.goal_net
    from dataclasses import replace

    sep = create_model(replace(TINY, shared_weights=False))
    assert sep.embedding.state_net is not sep.embedding.goal_net
    n_shared = sum(p.numel() for p in shared.embedding.parameters())
    n_sep = sum(p.numel() for p in sep.embedding.parameters())
    assert n_sep > n_shared


def test_flow_inputs_have_six_channels_and_bad_shapes_fail():
    m = create_model(TINY, in_dim=6).eval()
    s, g = _clouds(c=6)
    assert m(s, g).shape == (4, 5)
    with pytest.raises(ValueError, match=r"\(B, N, 6\)"):
        m(*_clouds(c=3))
    with pytest.raises(ValueError):
        PointNetEncoder(in_dim=4)


def test_registry_of_architecture_files():
    assert {"dm-paper", "dm-cpu", "dm-small", "dm-tiny"} <= set(list_models())
    with pytest.raises(InputError, match="Available: .*dm-small"):
        model_config("dm-nope")
    with pytest.raises(InputError, match="unknown key"):
        create_model({"n_points": 8, "widht": 3})


def test_frozen_embedding_does_not_change_during_action_training():
    m = create_model(TINY)
    m.freeze_embedding(True)
    before = {k: v.clone() for k, v in m.embedding.state_dict().items()}  # weights and BatchNorm buffers
    head_before = [p.clone() for p in m.action_head.parameters()]
    opt = torch.optim.Adam([p for p in m.parameters() if p.requires_grad], lr=1e-2)
    m.train()
    assert not m.embedding.training  # BatchNorm statistics stay put
    for step in range(3):
        s, g = _clouds(seed=step)
        loss = ((m(s, g) - 0.3) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    for k, v in m.embedding.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert any(not torch.equal(a, b) for a, b in zip(head_before, m.action_head.parameters()))


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    m = create_model(TINY)
    s, g = _clouds(b=8)
    target = torch.rand(8, 5) * 2 - 1
    opt = torch.optim.SGD(m.parameters(), lr=0.05)

    def loss_now():
        m.eval()
        with torch.no_grad():
            return float(((m(s, g) - target) ** 2).mean())

    before = loss_now()
    m.train()
    loss = ((m.predict_action(s, g)[0] - target) ** 2).mean()
    opt.zero_grad()
    loss.backward()
    opt.step()
    assert loss_now() < before


def test_checkpoint_reproduces_predictions(tmp_path):
    torch.manual_seed(1)
    m = create_model(TINY, in_dim=6)
    m.train()
    s, g = _clouds(c=6)
    m(s, g)  # move the BatchNorm statistics away from their initial values
    m.eval()
    with torch.no_grad():
        want = m(s, g)
    path = tmp_path / "best.pt"
    save_checkpoint(path, m, kind="actions", config={"note": "test"}, model_name="custom", representation="flow")
    m2, blob = load_checkpoint(path)
    assert blob["representation"] == "flow" and blob["in_dim"] == 6
    assert set(blob["action_bounds"]) == {"x", "y", "z", "rz", "d"}
    with torch.no_grad():
        assert torch.equal(m2(s, g), want)


def test_foreign_checkpoint_is_bad_input(tmp_path):
    p = tmp_path / "x.pt"
    torch.save({"weights": 1}, p)
    with pytest.raises(InputError, match="not an action-model checkpoint"):
        load_checkpoint(p)
    with pytest.raises(InputError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")


@pytest.mark.parametrize("name", list_models())
def test_every_architecture_file_builds_and_predicts(name):
    cfg = model_config(name)
    m = create_model(name).eval()
    s, g = _clouds(b=2, n=cfg.n_points)
    with torch.no_grad():
        a = m(s, g)
        z, _ = m.embed(s, g)
    assert a.shape == (2, 5) and z.shape == (2, cfg.latent_dim)
    assert m.embedding.state_net.out_dim == cfg.local_dim + cfg.global_dim


def test_centred_model_is_translation_equivariant():
    """Moving both clouds by t moves the predicted grasp point by t and leaves rz and d alone."""
    from dataclasses import replace

    from pipeline.world.base import ACTION_BOUNDS

    torch.manual_seed(0)
    m = create_model(replace(TINY, centre=True)).eval()
    lift = torch.tensor([0.0, 0.0, 0.04])  # mid-height, so no clamping at the bounds
    s, g = (c + lift for c in _clouds())
    t = torch.tensor([0.01, -0.005, 0.004])
    with torch.no_grad():
        a0, a1 = m(s, g), m(s + t, g + t)
    half_range = torch.tensor([(ACTION_BOUNDS[k][1] - ACTION_BOUNDS[k][0]) / 2 for k in "xyz"])
    assert torch.allclose(a1[:, :3] - a0[:, :3], t / half_range, atol=1e-5)
    assert torch.allclose(a1[:, 3:], a0[:, 3:], atol=1e-5)
    # the grasp point stays within offset_range of the state centroid (normalised units)
    from pipeline.action_model.model import normalized_centroid

    assert ((a0[:, :3] - normalized_centroid(s)).abs() <= m.cfg.offset_range + 1e-6).all()


def test_centred_frozen_training_uses_the_anchor():
    """The latent path (DM frozen) and the cloud path give the same action for a centred model."""
    from dataclasses import replace

    from pipeline.action_model.train import state_anchors

    m = create_model(replace(TINY, centre=True)).eval()
    s, g = _clouds()
    with torch.no_grad():
        z, _ = m.embed(s, g)
        via_latent = m.action_from_latent(z, torch.as_tensor(state_anchors(s.numpy())))
        assert torch.allclose(via_latent, m(s, g), atol=1e-6)
    with pytest.raises(ValueError, match="anchor"):
        m.action_from_latent(z)
