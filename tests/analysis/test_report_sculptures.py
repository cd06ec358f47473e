"""The report shows every final sculpture (shape x source) and names each missing score with its reason."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from analysis.scores_table import missing_scores
from evaluation.clip_models import ClipConfig
from evaluation.llm_rating import LLMRatingConfig
from evaluation.scores import ScoreConfig, score_trials
from evaluation.synthetic import make_synthetic_trial
from pipeline.cli.main import main
from pipeline.common.io import read_json, write_json
from pipeline.trial.ratings import shape_order


def _trials(tmp_path):
    roots = []
    for shape in ("line", "X"):
        for source in ("oracle", "pipeline"):
            root = make_synthetic_trial(tmp_path / f"{shape}-{source}", shape=shape, steps=2, points=300, goal=True)
            meta = read_json(root / "trial.json")
            write_json(root / "trial.json", {**meta, "source": source})
            roots.append(root)
    cfg = ScoreConfig(clip=ClipConfig(cache_dir=str(tmp_path / "no-weights")), pointclip_enabled=False,
                      llm=LLMRatingConfig("none"))
    score_trials(roots, cfg, progress=False, warn=lambda m: None)
    return roots


def test_the_report_shows_the_sculptures_and_says_what_is_missing(tmp_path, capsys):
    roots = _trials(tmp_path)
    out = tmp_path / "report"
    assert main(["report", "--scores", *map(str, roots), "--out", str(out), "--bootstrap", "0"]) == 0
    md = (out / "report.md").read_text()
    assert "## The sculptures" in md and "figures/sculptures.png" in md
    grid = Image.open(out / "figures" / "sculptures.png")
    assert grid.width > 2 * 200 and grid.height > 2 * 200  # two sources across, two shapes down
    assert "CLIP: not computed for 4 of 4 trials: CLIP weights" in md
    assert "LLM rating: not computed for 4 of 4 trials: LLM rating disabled" in md
    assert md.index("| X |") < md.index("| line |")  # Table 2 in the paper's shape order
    assert "sculptures" in (out / "report.html").read_text()


def test_missing_scores_groups_trials_by_reason():
    s = [{"clip": {"available": False, "reason": "no weights"}, "geometry": None, "geometry_reason": "no goal"},
         {"clip": {"available": True}, "geometry": {"cd": 0.1}},
         {"clip": {"available": False, "reason": "no weights"}, "geometry": None, "geometry_reason": "no goal"}]
    assert missing_scores(s) == ["CLIP: not computed for 2 of 3 trials: no weights",
                                 "Geometry: not computed for 2 of 3 trials: no goal"]
    assert shape_order(["dog", "pottery", "X", "cat", "X"]) == ["X", "pottery", "dog", "cat"]
    json.dumps(s)


def test_error_bars_stay_on_the_rating_scale():
    from analysis.figures import scale_error_bars

    below, above = scale_error_bars([4.6, 1.2, 3.0], [0.8, 0.5, 1.0])
    assert above == pytest.approx([0.4, 0.5, 1.0]) and below == pytest.approx([0.8, 0.2, 1.0])


def test_report_leaves_out_a_folder_without_trials_and_says_so(tmp_path, capsys):
    roots = _trials(tmp_path)
    (tmp_path / "logs").mkdir()
    out = tmp_path / "report"
    assert main(["report", "--scores", *map(str, roots), str(tmp_path / "logs"), "--out", str(out),
                 "--bootstrap", "0", "--no-figures"]) == 0
    assert "holding no scored trial: " + str(tmp_path / "logs") in (out / "report.md").read_text()
    assert main(["report", "--scores", str(tmp_path / "logs"), "--out", str(tmp_path / "r2")]) == 2
