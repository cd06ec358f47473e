"""CLIP scores with a tiny CLIP built from a config with random weights (the scores mean nothing;
the tests check the score path, batching and weight handling, not CLIP's judgement)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from evaluation.clip_models import CLIP_PRESETS, ClipConfig, load_clip, preset, resolve_weights
from evaluation.clip_score import ClipScorer
from evaluation.llm_rating import LLMRatingConfig
from evaluation.scores import ScoreConfig, TrialScorer, is_current, score_trials
from evaluation.synthetic import make_synthetic_trial, splat, ellipsoid
from pipeline.common.errors import InputError

torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def tiny_bundle():
    return load_clip(preset("tiny-random", batch_size=4))


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    root = tmp_path_factory.mktemp("trials") / "column-0"
    return make_synthetic_trial(root, shape="column", steps=4, points=800, seed=3, goal=True)


def test_tiny_clip_random_weights_batching_equals_one_by_one(tiny_bundle, rng):
    images = [splat(ellipsoid(400, (0.02, 0.02, h), rng), 96) for h in (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07)]
    texts = ["a column shape in clay", "column", "a clay flower"]
    batched = ClipScorer(tiny_bundle).score(images, texts)  # batches of 4: 4 + 3
    one = ClipScorer(replace(tiny_bundle, config=replace(tiny_bundle.config, batch_size=1)))
    singles = np.concatenate([one.score([im], texts) for im in images])
    assert batched.shape == (7, 3)
    np.testing.assert_allclose(batched, singles, atol=1e-5)
    assert np.all(np.abs(batched) <= 1 + 1e-6)
    # Different images get different embeddings (the path is not constant).
    assert np.ptp(batched[:, 0]) > 0


def test_tiny_clip_random_weights_are_seeded(tiny_bundle, rng):
    img = [splat(ellipsoid(300, (0.02, 0.02, 0.03), rng), 64)]
    again = load_clip(preset("tiny-random", batch_size=4))
    other = load_clip(preset("tiny-random", seed=1))
    a = ClipScorer(tiny_bundle).score(img, ["column"])
    assert np.allclose(a, ClipScorer(again).score(img, ["column"]), atol=1e-6)
    assert not np.allclose(a, ClipScorer(other).score(img, ["column"]), atol=1e-4)


def test_tiny_clip_checkpoint_file_loads_the_same_weights(tiny_bundle, tmp_path, rng):
    ckpt = tmp_path / "tiny.pt"
    torch.save(tiny_bundle.model.state_dict(), ckpt)
    cfg = ClipConfig(model="clay-tiny", pretrained="random", checkpoint=str(ckpt), seed=99)
    status = resolve_weights(cfg)
    assert status.available and status.path == str(ckpt.resolve()) and not status.random
    loaded = load_clip(cfg, status)
    img = [splat(ellipsoid(300, (0.02, 0.02, 0.03), rng), 64)]
    np.testing.assert_allclose(ClipScorer(loaded).score(img, ["a clay column"]),
                               ClipScorer(tiny_bundle).score(img, ["a clay column"]), atol=1e-6)


def test_clip_weights_unavailable_offline_says_how_to_provide_them(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    status = resolve_weights(ClipConfig(cache_dir=str(tmp_path)))
    assert not status.available
    assert "--clip-checkpoint" in status.reason and "ViT-B-32/openai" in status.reason
    assert "\n" not in status.reason


def test_clip_config_errors_name_field_and_choices(tmp_path):
    with pytest.raises(InputError, match="clip.model.*Available: .*ViT-B-32"):
        resolve_weights(ClipConfig(model="ViT-Nope"))
    with pytest.raises(InputError, match="clip.pretrained.*openai"):
        resolve_weights(ClipConfig(pretrained="not-a-tag"))
    with pytest.raises(InputError, match="clip.checkpoint"):
        resolve_weights(ClipConfig(checkpoint=str(tmp_path / "missing.pt")))
    with pytest.raises(InputError, match="Available: tiny-random"):
        CLIP_PRESETS.create("nope")


def test_tiny_clip_random_weights_score_path_end_to_end(trial):
    cfg = ScoreConfig(clip=preset("tiny-random"))
    scores = TrialScorer(cfg).score(trial)
    json.dumps(scores)  # plain JSON
    assert scores["trial"] == "column-0" and scores["shape"] == "column" and scores["seed"] == 3
    clip = scores["clip"]
    assert clip["available"] and clip["random_weights"] and clip["camera"] == "iso"
    assert [s["step"] for s in clip["steps"]] == [0, 1, 2, 3, "final"]
    assert set(clip["steps"][0]["scores"]) == set(clip["templates"])
    assert "a {shape} shape in clay" in clip["templates"]
    assert scores["summary"]["clip"] == clip["steps"][-1]["scores"]["a {shape} shape in clay"]
    pc = scores["pointclip"]
    assert pc["available"] and pc["views"] == 10 and len(pc["view_weights"]) == 10
    assert scores["summary"]["pointclip"] == pc["steps"][-1]["scores"]["{shape}"]
    fits = {(f["metric"], f["template"]) for f in scores["fits"]}
    assert ("clip", "a {shape} shape in clay") in fits and ("pointclip", "{shape}") in fits
    assert all(f["n"] == 4 for f in scores["fits"])  # numbered steps only
    assert scores["config"]["clip"]["model"] == "clay-tiny"
    assert scores["geometry"]["goal"] == "goal.ply"


def test_score_without_weights_still_writes_other_scores(trial, tmp_path):
    warnings = []
    cfg = ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "empty-cache")))
    out = score_trials([trial], cfg, force=True, progress=False, warn=warnings.append)
    assert out == [(trial, "scored")]
    scores = json.loads((trial / "scores.json").read_text())
    assert scores["clip"]["available"] is False and "--clip-checkpoint" in scores["clip"]["reason"]
    assert scores["pointclip"]["available"] is False
    assert scores["summary"]["clip"] is None and scores["fits"] == []
    assert scores["summary"]["cd"] is not None and scores["summary"]["iou"] is not None
    assert len(warnings) == 1


def test_score_trials_resumes_and_force_rescoring(tmp_path):
    a = make_synthetic_trial(tmp_path / "a", steps=2, points=400, seed=1)
    b = make_synthetic_trial(tmp_path / "b", steps=2, points=400, seed=2)
    cfg = ScoreConfig(clip=preset("tiny-random"), pointclip_enabled=False, llm=LLMRatingConfig("none"))
    assert [s for _, s in score_trials([a], cfg, progress=False)] == ["scored"]
    stamp = (a / "scores.json").read_text()
    assert is_current(a, cfg) and not is_current(b, cfg)
    assert [s for _, s in score_trials([a, b], cfg, progress=False)] == ["skipped", "scored"]
    assert (a / "scores.json").read_text() == stamp
    # device and batch size do not change the scores, so they do not force a re-score
    assert is_current(a, replace(cfg, clip=replace(cfg.clip, batch_size=3)))
    assert not is_current(a, replace(cfg, camera="top"))
    assert [s for _, s in score_trials([a], cfg, force=True, progress=False)] == ["scored"]
    # a trial that grew (a resumed run finished more steps) is scored again
    from pipeline.trial import TrialWriter

    w = TrialWriter.resume(a)
    w.write_step(2, action={}, cloud=ellipsoid(300, (0.02, 0.02, 0.04), np.random.default_rng(0)))
    assert not is_current(a, cfg)
    assert [s for _, s in score_trials([a], cfg, progress=False)] == ["scored"]


def test_score_bad_trial_path_is_input_error_before_any_work(tmp_path):
    a = make_synthetic_trial(tmp_path / "a", steps=1, points=300)
    with pytest.raises(InputError, match="not a trial directory"):
        score_trials([a, tmp_path / "missing"], ScoreConfig(clip=preset("tiny-random")), progress=False)
    with pytest.raises(InputError, match="no trial"):
        score_trials([], ScoreConfig(clip=preset("tiny-random")), progress=False)
    assert not (a / "scores.json").exists()


def test_sculpt_score_cli_with_tiny_clip(tmp_path, capsys):
    from pipeline.cli.main import main

    a = make_synthetic_trial(tmp_path / "a", steps=2, points=300)
    rc = main(["score", str(a), "--clip-model", "clay-tiny", "--clip-pretrained", "random", "--camera", "top",
               "--set", "pointclip.projection.views=4", "--quiet"])
    assert rc == 0
    scores = json.loads((a / "scores.json").read_text())
    assert scores["clip"]["camera"] == "top" and scores["pointclip"]["views"] == 4
    assert scores["config"]["pointclip"]["projection"]["views"] == 4
    assert "scored" in capsys.readouterr().out
    assert main(["score", str(tmp_path / "nope")]) == 2
    assert main(["score", str(a), "--set", "clip.nope=1"]) == 2


@pytest.mark.parametrize("name", CLIP_PRESETS.names())
def test_clip_presets_resolve_offline(name, tmp_path, monkeypatch):
    """Every registered preset names a known architecture and tag, and decides its weights offline."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    cfg = preset(name, cache_dir=str(tmp_path))
    status = resolve_weights(cfg)
    if cfg.pretrained == "random":
        assert status.available and status.random and status.path is None
    else:
        assert not status.available and cfg.model in status.reason  # nothing is cached in tmp_path


def test_pick_image_prefers_requested_size_then_nearest(tmp_path):
    from evaluation.scores import pick_image

    imgs = {("iso", 512): tmp_path / "a", ("iso", 224): tmp_path / "b", ("top", 224): tmp_path / "c"}
    assert pick_image(imgs, "iso", 224) == tmp_path / "b"
    assert pick_image({("iso", 512): tmp_path / "a", ("iso", 128): tmp_path / "d"}, "iso", 300) == tmp_path / "a"
    assert pick_image(imgs, "side", 224) is None
