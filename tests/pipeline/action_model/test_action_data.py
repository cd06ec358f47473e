"""Grasp dataset (shapes, grasps, splits, resumable collection, the committed sample), the synthetic
pre-training set and the three representations."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.action_model import grasp_data as gd
from pipeline.action_model.pretrain_data import PretrainSet, make_pretrain_set
from pipeline.action_model.representation import (StackPairs, frame_anchors, from_frame, input_dim, make_inputs,
                                                   to_frame)
from pipeline.action_model.toy import toy_dataset
from pipeline.common.errors import InputError
from pipeline.geometry.distances import chamfer, emd
from pipeline.world.base import ACTION_BOUNDS, action_bounds_arrays
from repo_paths import TESTS_DATA

SAMPLE = TESTS_DATA / "action_sample"


def test_random_stacks_are_supported_and_connected(rng):
    from scipy.ndimage import label

    for n in (1, 5, 12, 30):
        occ = gd.random_stack(rng, n)
        assert occ.sum() == n and gd.supported(occ)
        assert label(occ)[1] == 1  # one face-connected piece
        order = gd.placement_order(occ)
        placed = np.zeros_like(occ)
        for i, j, k in order:  # bottom-up: each cell rests on the table or on an earlier one
            assert k == 0 or placed[i, j, k - 1]
            placed[i, j, k] = True


def test_goal_shapes_are_never_collected():
    cfg = gd.CollectConfig(template_fraction=1.0)
    ids = {gd.episode_shape(cfg, e)[0] for e in range(60)}
    assert all(s.startswith("template:") for s in ids)
    assert not {f"template:{n}" for n in gd.GOAL_SHAPES} & ids
    for name in gd.GOAL_SHAPES:  # but they exist for the synthetic-goal experiment
        assert gd.supported(gd.template_occupancy(name)) and gd.template_occupancy(name).any()


def test_split_keeps_test_shapes_unseen():
    ds = toy_dataset(n_episodes=40, grasps=3)
    train = set(ds.part("train").shape_id)
    test = set(ds.part("test").shape_id)
    val = set(ds.part("val").shape_id)
    assert train and test and not (train & test) and not (train & val)
    cfg = gd.CollectConfig()
    for name in gd.GOAL_SHAPES:
        assert gd.split_of(f"template:{name}", cfg) == "test"
    # the same geometry always lands in the same split, whatever the episode
    occ = gd.random_stack(np.random.default_rng(1), 7)
    assert gd.shape_id_of("random", occ) == gd.shape_id_of("random", occ.copy())


def test_sampled_grasps_aim_at_the_clay(rng):
    ds = toy_dataset(n_episodes=1, grasps=1)
    clusters = ds.state_clusters[0]
    cfg = gd.CollectConfig()
    for _ in range(50):
        g, sel = gd.sample_grasp(clusters, clusters.reshape(-1, 3), cfg, rng, z_min=0.012, d_max=0.04)
        c = clusters.mean(1)
        assert sel == int(np.argmin(((c - g.as_array()[:3]) ** 2).sum(1)))
        assert np.linalg.norm(c[sel] - g.as_array()[:3]) < 0.03
        assert g.z >= 0.012 and g.d < 0.04 and abs(g.rz) <= cfg.rz_limit * np.pi / 2 + 1e-9
        lo, hi = ACTION_BOUNDS["d"]
        assert lo <= g.d <= hi


def _fake_episode(cfg, e):
    ds = toy_dataset(n_episodes=1, grasps=cfg.grasps_per_shape, seed=100 + e)
    return {"state_clusters": ds.state_clusters.astype(np.float16), "next_clusters": ds.next_clusters.astype(np.float16),
            "actions": ds.actions, "selected": ds.selected, "next_selected": ds.selected,
            "contact": np.ones(len(ds), bool), "shape_id": np.array([f"random:{e:04x}"] * len(ds)),
            "episode": np.full(len(ds), e), "step": np.arange(len(ds)), "occupancy": np.zeros((5, 5, 5), bool),
            "refused": np.int64(0)}


def _recording_episodes():
    """(episodes run, an episode_fn making fake episodes that records each episode index it is given)."""
    seen: list[int] = []

    def fn(cfg, e):
        seen.append(e)
        return _fake_episode(cfg, e)

    return seen, fn


def test_collection_resumes_where_it_stopped(tmp_path):
    calls, fn = _recording_episodes()

    cfg = gd.CollectConfig(n=6, grasps_per_shape=2)
    s1 = gd.collect(cfg, tmp_path, progress=False, episode_fn=fn)
    assert s1["new"] == 3 and s1["tuples"] == 6 and calls == [0, 1, 2]
    gd.shard_path(tmp_path, 1).unlink()  # as if killed before episode 1 was written
    s2 = gd.collect(gd.CollectConfig(n=10, grasps_per_shape=2), tmp_path, progress=False, episode_fn=fn)
    assert calls[3:] == [1, 3, 4] and s2["skipped"] == 2 and s2["tuples"] == 10
    ds = gd.load_dataset(tmp_path)
    assert len(ds) == 10 and ds.state_clusters.dtype == np.float32
    assert (tmp_path / "collect.json").exists()
    with pytest.raises(InputError, match="other settings"):
        gd.collect(gd.CollectConfig(n=10, grasps_per_shape=3), tmp_path, progress=False, episode_fn=fn)
    with pytest.raises(InputError, match="unknown executor"):
        gd.collect(gd.CollectConfig(n=2, grasps_per_shape=2), tmp_path / "b", executor="dask", progress=False,
                   episode_fn=fn)


def test_committed_sample_loads_with_unseen_test_shapes():
    ds = gd.load_dataset(SAMPLE)
    assert len(ds) >= 6
    assert ds.state_clusters.shape[1:] == (10, 256, 3) and ds.next_clusters.shape == ds.state_clusters.shape
    a = ds.actions_normalized()
    assert a.shape == (len(ds), 5) and np.all(np.abs(a) <= 1)
    assert not set(ds.part("train").shape_id) & set(ds.part("test").shape_id)
    assert all(len(ds.part(s)) for s in gd.SPLITS)
    s, n = ds.selected_pairs()
    assert s.shape == (len(ds), 256, 3)
    assert np.all(s[:, :, 2] > -0.005)  # clay points are on or above the table
    with pytest.raises(InputError, match="no collect.json"):
        gd.load_dataset(SAMPLE / "shards")


def test_pretrain_pairs_are_labelled_with_cd_and_emd(rng, tmp_path):
    base = toy_dataset(n_episodes=2, grasps=1, p=48).state_clusters
    ps = make_pretrain_set(base, 12, rng)
    s, n = ps.selected_pairs()
    assert s.shape == n.shape == (12, 48, 3)
    for t in range(12):
        assert ps.cd[t] == pytest.approx(chamfer(s[t], n[t]))
        assert ps.emd[t] == pytest.approx(emd(s[t], n[t]))
    assert np.all(ps.cd > 0)
    assert np.allclose(ps.target(0.25), 0.25 * ps.cd + 0.75 * ps.emd)
    full = list(ps.full_pairs())
    assert full[0][0].shape == (base.shape[1] * 48, 3)
    for t in range(3):  # the pair's clusters sit in their stack; the other clusters are the base's
        b, c = ps.base_index[t], ps.cluster[t]
        before, after = full[t][0].reshape(base.shape[1], 48, 3), full[t][1].reshape(base.shape[1], 48, 3)
        assert np.array_equal(before[c], s[t]) and np.array_equal(after[c], n[t])
        others = np.arange(base.shape[1]) != c
        assert np.array_equal(before[others], base[b][others]) and np.array_equal(after[others], base[b][others])
    ps.save(tmp_path / "p.npz")
    back = PretrainSet.load(tmp_path / "p.npz")
    assert np.array_equal(back.next_cluster, ps.next_cluster) and list(back.functions) == list(ps.functions)


@pytest.mark.parametrize("rep", ["cluster", "full", "flow", "context"])
def test_representations_give_model_inputs(rep):
    ds = toy_dataset(n_episodes=2, grasps=2, p=40)
    s, g = make_inputs(rep, ds, 24)
    assert s.shape == g.shape == (4, 24, input_dim(rep)) and s.dtype == np.float32
    if rep == "flow":  # goal = state + flow, with the flow as extra channels
        assert np.allclose(g[..., :3], s[..., :3] + s[..., 3:], atol=1e-6)
    if rep == "cluster":
        st, _ = ds.selected_pairs()
        assert np.all(np.isin(s[0].view([("", s.dtype)] * 3), st[0].view([("", st.dtype)] * 3)))


def test_context_frames_the_whole_clay_at_the_selected_cluster():
    ds = toy_dataset(n_episodes=2, grasps=2, p=40)
    state, goal = ds.selected_pairs()
    anchors = frame_anchors("context", ds)
    assert np.allclose(anchors, state.mean(1), atol=1e-6) and frame_anchors("full", ds) is None
    s, g = make_inputs("context", ds, 24)
    fs, fg = make_inputs("full", ds, 24)
    assert np.allclose(s, fs - anchors[:, None], atol=1e-6) and np.allclose(g, fg - anchors[:, None], atol=1e-6)
    # the scene moved on the table: the same inputs, and the framed action means the moved grasp
    shift = np.array([0.004, -0.003, 0.0], np.float32)
    moved = StackPairs(ds.state_clusters + shift, ds.next_clusters + shift, ds.selected)
    s2, g2 = make_inputs("context", moved, 24)
    assert np.allclose(s2, s, atol=1e-5) and np.allclose(g2, g, atol=1e-5)
    a = ds.actions_normalized()
    framed = to_frame(a, anchors)
    assert np.allclose(framed[:, 3:], a[:, 3:]) and np.allclose(from_frame(framed, anchors), a, atol=1e-6)
    a_moved = from_frame(framed, frame_anchors("context", moved))
    lo, hi = action_bounds_arrays()
    assert np.allclose((a_moved - a)[:, :3], 2 * shift / (hi - lo)[:3], atol=1e-5)
    assert np.array_equal(to_frame(a, None), a)


def test_stack_pairs_validate_shapes():
    with pytest.raises(ValueError, match=r"\(T, K, P, 3\)"):
        StackPairs(np.zeros((2, 10, 8, 3)), np.zeros((2, 10, 9, 3)), [0, 1])


def test_collection_parts_split_the_episodes(tmp_path):
    done, fn = _recording_episodes()

    cfg = gd.CollectConfig(n=10, grasps_per_shape=2)
    a = gd.collect(cfg, tmp_path, progress=False, part=(0, 2), episode_fn=fn)
    b = gd.collect(cfg, tmp_path, progress=False, part=(1, 2), episode_fn=fn)
    assert sorted(done) == [0, 1, 2, 3, 4] and a["new"] == 3 and b["new"] == 2 and b["tuples"] == 10
    with pytest.raises(InputError, match="I/N"):
        gd.collect(cfg, tmp_path, progress=False, part=(2, 2), episode_fn=fn)


def test_ray_executor_without_ray_is_a_clear_error(tmp_path, capsys):
    import importlib.util

    from pipeline.cli.main import main

    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed here; this checks the message where it is not")
    assert main(["train", "collect", "--out", str(tmp_path), "--n", "2", "--executor", "ray", "--quiet"]) == 2
    assert "pip install 'claysculpt[ray]'" in capsys.readouterr().err
    assert main(["train", "collect", "--out", str(tmp_path), "--part", "x", "--quiet"]) == 2


def test_an_episode_can_press_the_shape_before_its_grasps():
    """presses_per_shape: the built shape is pressed first (lower, as the pipeline's refinement leaves it),
    then grasped; the episode's tuples start from the pressed clay."""
    cfg = gd.CollectConfig(preset="ci", n=2, grasps_per_shape=1, template_fraction=0.0, random_cells=(3, 3),
                           presses_per_shape=2, press_fraction=(0.5, 0.6))
    plain = gd.collect_episode(gd.CollectConfig(**{**cfg.__dict__, "presses_per_shape": 0}), 0)
    pressed = gd.collect_episode(cfg, 0)
    assert pressed["state_clusters"].shape == plain["state_clusters"].shape
    height = lambda ep: float(np.asarray(ep["state_clusters"][0], np.float32)[..., 2].mean())  # noqa: E731
    assert height(pressed) < height(plain) - 0.001  # the same balls, pressed: lower on average
    with pytest.raises(InputError, match="press_fraction"):
        gd.CollectConfig(presses_per_shape=1, press_fraction=(0.9, 0.5)).validate()
