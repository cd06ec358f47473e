"""Geometry scores of scores.json: every trial against its own planned goal (goal.ply, else the smooth
goal of plan.json's prior), whatever its source; missing with a reason when neither is there."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.clip_models import ClipConfig
from evaluation.geometry_scores import FROM_PLAN, GeometryConfig, find_goal, geometry_scores
from evaluation.llm_rating import LLMRatingConfig
from evaluation.scores import ScoreConfig, TrialScorer
from evaluation.synthetic import ellipsoid, make_synthetic_trial
from pipeline.common.errors import InputError
from pipeline.common.io import read_json, read_ply, write_json
from pipeline.common.seeding import make_rng

distances = pytest.importorskip("pipeline.geometry.distances", reason="pipeline.geometry is not in this checkout")


def _cfg(tmp_path, **kw):
    # weights cannot be in an empty cache: CLIP is skipped, so these tests need no model
    return ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "no-cache")), pointclip_enabled=False,
                       llm=LLMRatingConfig("none"), **kw)


def _score(tmp_path, root):
    return TrialScorer(_cfg(tmp_path), warn=lambda m: None).score(root)


def test_score_geometry_against_goal_file(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=2, points=500, goal=True)
    scores = _score(tmp_path, root)
    g = scores["geometry"]
    assert g["goal"] == "goal.ply" and g["against"] == "planned goal" and g["points"] == 500
    final, goal = read_ply(root / "final" / "cloud.ply")[0], read_ply(root / "goal.ply")[0]
    assert g["cd"] == pytest.approx(distances.chamfer(final, goal))
    assert g["hd"] == pytest.approx(distances.hausdorff(final, goal))
    assert g["emd"] == pytest.approx(distances.emd(final, goal, method="exact"))
    assert 0 <= g["iou"] <= 1
    assert scores["summary"]["cd"] == g["cd"] and scores["summary"]["iou"] == g["iou"]
    assert scores["llm_rating"]["available"] is False and scores["summary"]["llm"] is None
    assert "planned goal" in scores["metrics"]["cd"]["label"]  # tables title the column so
    json.dumps(scores)


def test_score_geometry_subsamples_to_equal_sizes_seeded(rng):
    a, b = rng.normal(size=(900, 3)), rng.normal(size=(700, 3))
    cfg = GeometryConfig(max_points=256, seed=4)
    g1, g2 = geometry_scores(a, b, cfg), geometry_scores(a, b, cfg)
    assert g1 == g2 and g1["points"] == 256
    assert geometry_scores(a, a, GeometryConfig(max_points=2000))["cd"] == 0.0


@pytest.mark.parametrize("source", ["pipeline", "oracle", "human"])
def test_score_geometry_without_goal_or_plan_is_null_with_reason(tmp_path, source):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300, source=source)
    scores = _score(tmp_path, root)
    assert scores["geometry"] is None
    assert scores["geometry_reason"] == "no goal: the trial has neither goal.ply nor plan.json"
    assert all(scores["summary"][k] is None for k in ("cd", "emd", "hd", "iou"))


def test_score_geometry_goal_outside_trial_is_input_error(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300)
    meta = read_json(root / "trial.json")
    write_json(root / "trial.json", {**meta, "goal": "../elsewhere.ply"})
    with pytest.raises(InputError, match="goal"):
        find_goal(root)


# --- trials made by the pipeline's own code (plan, goal.ply), up to the world ----------------------------

def _real_trial(root, prompt: str, source: str, *, goal_ply: bool, final: np.ndarray, seed: int = 0):
    """A trial whose trial.json, plan.json and (with ``goal_ply``) goal.ply are written by the pipeline's
    own functions for ``source`` (the planner with the rule reasoner, or the oracle's plan), with
    ``final`` as its final cloud; without ``goal_ply`` it is a trial from before goal.ply existed."""
    pytest.importorskip("pipeline.prior", reason="pipeline.prior is not in this checkout")
    from pipeline.common.config import to_dict
    from pipeline.runner.config import TrialConfig
    from pipeline.runner.goal import trial_goal
    from pipeline.runner.steps import Timings
    from pipeline.runner.trial import shape_name
    from pipeline.trial import TrialWriter

    cfg = TrialConfig(prompt=prompt, seed=seed, source=source)
    writer = TrialWriter.create(root, prompt=prompt, seed=seed, config=to_dict(cfg), source=source,
                                shape=shape_name(prompt))
    if source == "oracle":
        from pipeline.runner.oracle import oracle_cells

        cells = oracle_cells(cfg, writer)
    else:
        from pipeline.runner.pipeline_sculptor import get_plan, make_backend_for

        cells = get_plan(cfg, writer, make_backend_for(cfg, writer), Timings())["cells"]
    if goal_ply:
        trial_goal(cfg, writer, cells)
    writer.write_final(cloud=final)
    writer.set_status("done")
    return root


def _final_cloud(seed=3):
    return ellipsoid(600, (0.02, 0.015, 0.012), make_rng(seed, "final"))


def test_score_geometry_pipeline_and_oracle_trials_of_one_template_both_get_it(tmp_path):
    """The issue: the pipeline trial got no geometry while the oracle's did, both from the same
    template. Older trials (no goal.ply) of both sources are measured against plan.json's prior."""
    from pipeline.prior.goal import goal_for

    final = _final_cloud()
    out = {}
    for source in ("pipeline", "oracle"):
        root = _real_trial(tmp_path / source, "a dog", source, goal_ply=False, final=final)
        s = _score(tmp_path, root)
        assert s["shape"] == "dog" and s["source"] == source
        assert s["geometry"] is not None, s.get("geometry_reason")
        assert s["geometry"]["goal"] == FROM_PLAN and s["geometry"]["goal_template"] == "dog"
        out[source] = s["geometry"]
    cells = read_json(tmp_path / "pipeline" / "plan.json")["cells"]
    assert sorted(map(tuple, cells)) == sorted(map(tuple, read_json(tmp_path / "oracle" / "plan.json")["cells"]))
    expected = geometry_scores(final, goal_for("a dog", cells).cloud, GeometryConfig())
    for source in out:
        assert {k: out[source][k] for k in ("cd", "emd", "hd", "iou")} == pytest.approx(
            {k: expected[k] for k in ("cd", "emd", "hd", "iou")}, rel=1e-6)


@pytest.mark.parametrize("source", ["pipeline", "oracle"])
def test_score_geometry_plan_prior_rebuilds_the_goal_ply_the_trial_wrote(tmp_path, source):
    """The plan.json prior gives the very goal the trial's goal.ply holds (pipeline.prior.goal's recipe)."""
    final = _final_cloud()
    new = _real_trial(tmp_path / "new", "a dog", source, goal_ply=True, final=final)
    old = _real_trial(tmp_path / "old", "a dog", source, goal_ply=False, final=final)
    g_new, _ = find_goal(new)
    g_old, _ = find_goal(old)
    assert g_new.name == "goal.ply" and g_new.template == "dog" and g_old.name == FROM_PLAN
    np.testing.assert_array_equal(g_old.cloud, g_new.cloud)
    a, b = _score(tmp_path, new)["geometry"], _score(tmp_path, old)["geometry"]
    assert a["goal"] == "goal.ply" and b["goal"] == FROM_PLAN
    assert {k: a[k] for k in ("cd", "emd", "hd", "iou")} == {k: b[k] for k in ("cd", "emd", "hd", "iou")}


@pytest.mark.parametrize("source", ["pipeline", "oracle", "human"])
def test_score_geometry_uses_the_planned_template_not_the_shape_name_again(tmp_path, source):
    """'a dolphin' matches no template well; sculpted with --nearest it was planned from 'fish' (what the
    prior gives for 'a dolphin'), while the shape name 'dolphin' matches 'star'. The geometry is against
    the template plan.json records, never a template re-guessed from the shape name."""
    from pipeline.prior import shape_prior
    from pipeline.prior.goal import goal_for
    from pipeline.trial import TrialWriter

    prior = shape_prior("fish")  # the record the planner writes for 'a dolphin' (same template, defaults)
    record = {**prior.describe(), "score": 0.5526, "used": True,
              "match": {"template": "fish", "score": 0.5526, "threshold": 0.63, "accepted": "nearest"}}
    final = _final_cloud()
    w = TrialWriter.create(tmp_path / "t", prompt="a dolphin", seed=2, config={}, source=source, shape="dolphin")
    w.write_plan({"prompt": "a dolphin", "cells": prior.cells(), "prior": record, "iterations": []})
    w.write_final(cloud=final)
    w.set_status("done")
    s = _score(tmp_path, tmp_path / "t")
    assert s["shape"] == "dolphin"
    assert s["geometry"] is not None, s.get("geometry_reason")
    assert s["geometry"]["goal"] == FROM_PLAN and s["geometry"]["goal_template"] == "fish"
    expected = geometry_scores(final, goal_for("fish", prior.cells(), seed=2).cloud, GeometryConfig())
    assert s["geometry"]["cd"] == pytest.approx(expected["cd"], rel=1e-6)
    assert s["geometry"]["emd"] == pytest.approx(expected["emd"], rel=1e-6)


def test_score_geometry_plan_without_prior_is_null_with_reason(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300, source="oracle")
    from pipeline.trial import TrialWriter

    TrialWriter(root).write_plan({"prompt": "column", "cells": [[2, 2, 0]], "prior": None, "iterations": []})
    s = _score(tmp_path, root)
    assert s["geometry"] is None and "plan.json records no prior" in s["geometry_reason"]
    assert s["geometry_reason"].startswith("no goal.ply")


def test_score_geometry_plan_prior_of_a_model_is_null_with_reason(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=1, points=300, source="pipeline")
    from pipeline.trial import TrialWriter

    TrialWriter(root).write_plan({"prompt": "column", "cells": [[2, 2, 0]], "iterations": [],
                                  "prior": {"name": "point_e", "params": {}, "backend": "point_e"}})
    s = _score(tmp_path, root)
    assert s["geometry"] is None and "'point_e'" in s["geometry_reason"]
