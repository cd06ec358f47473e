"""Geometry scores of scores.json: against a goal file named in trial.json, or the shape prior."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.clip_models import ClipConfig
from evaluation.geometry_scores import GeometryConfig, find_goal, geometry_scores
from evaluation.llm_rating import LLMRatingConfig
from evaluation.scores import ScoreConfig, TrialScorer
from evaluation.synthetic import make_synthetic_trial
from pipeline.common.errors import InputError
from pipeline.common.io import read_json, read_ply, write_json

distances = pytest.importorskip("pipeline.geometry.distances", reason="pipeline.geometry is not in this checkout")


def _cfg(tmp_path, **kw):
    # weights cannot be in an empty cache: CLIP is skipped, so these tests need no model
    return ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "no-cache")), pointclip_enabled=False,
                       llm=LLMRatingConfig("none"), **kw)


def test_score_geometry_against_goal_file(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=2, points=500, goal=True)
    scores = TrialScorer(_cfg(tmp_path), warn=lambda m: None).score(root)
    g = scores["geometry"]
    assert g["goal"] == "goal.ply" and g["points"] == 500
    final, goal = read_ply(root / "final" / "cloud.ply")[0], read_ply(root / "goal.ply")[0]
    assert g["cd"] == pytest.approx(distances.chamfer(final, goal))
    assert g["hd"] == pytest.approx(distances.hausdorff(final, goal))
    assert g["emd"] == pytest.approx(distances.emd(final, goal, method="exact"))
    assert 0 <= g["iou"] <= 1
    assert scores["summary"]["cd"] == g["cd"] and scores["summary"]["iou"] == g["iou"]
    assert scores["llm_rating"]["available"] is False and scores["summary"]["llm"] is None
    json.dumps(scores)


def test_score_geometry_subsamples_to_equal_sizes_seeded(rng):
    a, b = rng.normal(size=(900, 3)), rng.normal(size=(700, 3))
    cfg = GeometryConfig(max_points=256, seed=4)
    g1, g2 = geometry_scores(a, b, cfg), geometry_scores(a, b, cfg)
    assert g1 == g2 and g1["points"] == 256
    assert geometry_scores(a, a, GeometryConfig(max_points=2000))["cd"] == 0.0


def test_score_geometry_without_goal_is_null_with_reason(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300)
    scores = TrialScorer(_cfg(tmp_path), warn=lambda m: None).score(root)
    assert scores["geometry"] is None and "no goal" in scores["geometry_reason"]
    assert all(scores["summary"][k] is None for k in ("cd", "emd", "hd", "iou"))


def test_score_geometry_goal_outside_trial_is_input_error(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300)
    meta = read_json(root / "trial.json")
    write_json(root / "trial.json", {**meta, "goal": "../elsewhere.ply"})
    with pytest.raises(InputError, match="goal"):
        find_goal(root, read_json(root / "trial.json"), "column", "pipeline")


def test_score_geometry_oracle_trial_uses_the_shape_prior(tmp_path):
    pytest.importorskip("pipeline.prior", reason="pipeline.prior is not in this checkout")
    root = make_synthetic_trial(tmp_path / "t", shape="column", steps=1, points=300, source="oracle")
    name, goal, reason = find_goal(root, read_json(root / "trial.json"), "column", "oracle")
    assert reason is None and name.startswith("prior:templates") and goal.shape[1] == 3
    scores = TrialScorer(_cfg(tmp_path), warn=lambda m: None).score(root)
    assert scores["geometry"]["goal"] == name and np.isfinite(scores["geometry"]["cd"])
