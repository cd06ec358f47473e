"""The metric records (evaluation.metrics): scores.json carries one per summary score, and the tables
read them (a toy metric registered here reaches the scores table with no other change)."""

from __future__ import annotations

import json

import pytest

from analysis import scores_table, table2
from analysis.figures import METRIC_NAMES
from evaluation.clip_models import ClipConfig
from evaluation.fits import METRICS as TRAJECTORY
from evaluation.llm_rating import LLMRatingConfig
from evaluation.metrics import METRICS, Metric, records_of
from evaluation.scores import ScoreConfig, TrialScorer
from evaluation.synthetic import make_synthetic_trial
from pipeline.common.errors import InputError


def test_the_registry_holds_the_paper_scores_in_summary_order():
    assert METRICS.names() == ("clip", "pointclip", "llm", "cd", "emd", "hd", "iou")
    assert METRICS.trajectory_names() == TRAJECTORY == scores_table.TRAJECTORY_METRICS == ("clip", "pointclip")
    assert METRICS.get("llm").integer and METRICS.get("cd").direction == "lower"
    assert table2.DIGITS["clip"] == METRICS.get("clip").digits and METRIC_NAMES["pointclip"] == "PointCLIP-v2"
    with pytest.raises(InputError, match="Available: clip"):
        METRICS.get("ulip")


def test_a_scored_trial_carries_a_record_for_every_summary_value(tmp_path):
    root = make_synthetic_trial(tmp_path / "t", steps=2, points=300, goal=True)
    cfg = ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "none")), pointclip_enabled=False,
                      llm=LLMRatingConfig("none"))
    scores = json.loads(json.dumps(TrialScorer(cfg, warn=lambda m: None).score(root)))
    assert list(scores["summary"]) == list(scores["metrics"]) == list(METRICS.names())
    assert Metric.from_dict(scores["metrics"]["cd"]) == METRICS.get("cd")


def _scores(trial: str, summary: dict, metrics: dict | None = None) -> dict:
    out = {"trial": trial, "shape": "X", "source": "pipeline", "seed": 0, "summary": summary}
    if metrics is not None:
        out["metrics"] = metrics
    return out


def test_a_new_metric_reaches_the_scores_table_from_its_record(tmp_path, monkeypatch):
    toy = Metric("vlm", "VLM", "1-10 rating", 1, "higher", 1.0, 10.0, integer=True)
    monkeypatch.setitem(METRICS._items, "vlm", toy)
    records = METRICS.records()
    assert list(records)[-1] == "vlm"
    f = tmp_path / "scores.json"
    f.write_text(json.dumps(_scores("t0", {"clip": 0.3, "vlm": 7}, records)))
    df = scores_table.summary_rows(scores_table.load_many([f]))
    assert list(df.columns)[-1] == "vlm" and df["vlm"].tolist() == [7.0]
    f.write_text(json.dumps(_scores("t0", {"clip": 0.3, "vlm": 7.5}, records)))
    with pytest.raises(InputError, match=r"summary\.vlm"):  # its record says integer
        scores_table.load_scores(f)


def test_a_file_from_before_the_records_reads_with_the_registry(tmp_path):
    f = tmp_path / "scores.json"
    f.write_text(json.dumps(_scores("t0", {"clip": 0.3, "llm": 4})))
    s = scores_table.load_many([f])
    assert list(records_of(s)) == list(METRICS.names())
    assert list(scores_table.summary_rows(s).columns) == list(scores_table.ROW_COLUMNS)


def test_a_malformed_record_names_the_file(tmp_path):
    f = tmp_path / "scores.json"
    f.write_text(json.dumps(_scores("t0", {"clip": 0.3}, {"clip": {"name": "clip", "label": "CLIP"}})))
    with pytest.raises(InputError, match="scores.json"):
        scores_table.load_scores(f)
    with pytest.raises(ValueError, match="direction"):
        Metric("x", "X", "", 2, "up")
    with pytest.raises(ValueError, match="twice"):
        METRICS.register(METRICS.get("clip"))


def test_a_new_score_is_one_registration(tmp_path, monkeypatch):
    from evaluation.registry import SCORES, Score, ScoreOutput

    monkeypatch.setitem(METRICS._items, "steps_n", Metric("steps_n", "Steps", "count", 0, "lower", 0.0, None,
                                                          integer=True))

    def count_steps(scorer, view):
        return ScoreOutput({"n": len(view.frames)}, {"steps_n": len(view.reader.steps())})

    monkeypatch.setitem(SCORES._items, "steps", Score("steps", "steps", ("steps_n",), (), count_steps))
    root = make_synthetic_trial(tmp_path / "t", steps=3, points=200)
    cfg = ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "none")), pointclip_enabled=False,
                      llm=LLMRatingConfig("none"))
    scores = TrialScorer(cfg, warn=lambda m: None).score(root)
    assert scores["steps"] == {"n": 4} and scores["summary"]["steps_n"] == 3  # 3 steps and final/
    assert scores["metrics"]["steps_n"]["label"] == "Steps"
    f = tmp_path / "scores.json"
    f.write_text(json.dumps(scores))
    assert scores_table.summary_rows(scores_table.load_many([f]))["steps_n"].tolist() == [3.0]


def test_every_registered_score_fills_only_recorded_metrics_and_says_what_it_needs():
    from evaluation.registry import NEEDS, SCORES

    assert SCORES.names() == ("clip", "pointclip", "llm", "geometry")
    filled = [m for s in SCORES for m in s.metrics]
    assert sorted(filled) == sorted(METRICS.names()) and len(set(filled)) == len(filled)
    assert all(s.needs and set(s.needs) <= set(NEEDS) for s in SCORES)


def test_a_new_score_brings_its_own_settings_section(tmp_path, monkeypatch):
    from dataclasses import dataclass

    from evaluation.registry import SCORES, Score, ScoreOutput
    from evaluation.scores import check_score_config, config_digest
    from pipeline.common.config import layered

    @dataclass
    class StepOptions:
        weight: float = 1.0

        def check(self):
            if self.weight <= 0:
                raise InputError("must be positive", field="options.steps.weight", value=self.weight)

    monkeypatch.setitem(METRICS._items, "steps_w", Metric("steps_w", "Weighted steps", "count", 1, "lower", 0.0))

    def weighted(scorer, view):
        return ScoreOutput({"w": scorer.options("steps").weight}, {"steps_w": scorer.options("steps").weight * 2})

    plain = config_digest(check_score_config(ScoreConfig()))
    monkeypatch.setitem(SCORES._items, "steps", Score("steps", "steps", ("steps_w",), (), weighted,
                                                      options=StepOptions))
    cfg = layered(ScoreConfig, sets=["options.steps.weight=2.5", "llm.backend=\"none\"", "pointclip_enabled=false"])
    assert cfg.options == {"steps": {"weight": 2.5}}
    root = make_synthetic_trial(tmp_path / "t", steps=2, points=200)
    scores = TrialScorer(cfg, warn=lambda m: None).score(root)
    assert scores["steps"] == {"w": 2.5} and scores["summary"]["steps_w"] == 5.0
    assert scores["config"]["options"] == {"steps": {"weight": 2.5}}
    assert config_digest(check_score_config(cfg)) != plain
    with pytest.raises(InputError, match="options.steps.weight"):
        check_score_config(layered(ScoreConfig, sets=["options.steps.weight=-1"]))
    with pytest.raises(InputError, match="unknown key"):
        layered(ScoreConfig, sets=["options.steps.speed=1"])
    with pytest.raises(InputError, match="takes no options"):
        check_score_config(ScoreConfig(options={"llm": {}}))


def test_no_declared_settings_leave_the_digest_as_it_was():
    """Without a score that declares settings, the digest is the one of configs before options existed,
    so trials scored before are not re-scored for it."""
    import hashlib

    from evaluation.scores import _NOT_IN_DIGEST, check_score_config, config_digest
    from pipeline.common.config import to_dict
    from pipeline.common.io import dumps

    cfg = check_score_config(ScoreConfig())
    assert cfg.options == {}
    before = to_dict(cfg)
    before.pop("options")
    for section, key in _NOT_IN_DIGEST:
        before.get(section, {}).pop(key, None)
    assert config_digest(cfg) == hashlib.sha256(dumps(before, sort_keys=True).encode()).hexdigest()[:16]
