"""sculpt report --synthetic-raters: a report from a folder of scored trials before any survey; the
synthetic ratings are seeded and labelled as such everywhere."""

from __future__ import annotations

import json

import pandas as pd

from pipeline.cli.main import main
from report_inputs import make_inputs


def test_report_with_synthetic_ratings(tmp_path):
    trials, _, _ = make_inputs(tmp_path, n_raters=1)
    out = tmp_path / "reports" / "example"
    args = ["report", "--scores", str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(out),
            "--title", "claysculpt example report", "--no-figures"]
    assert main([*args, "--bootstrap", "50"]) == 0
    ratings = pd.read_csv(tmp_path / "reports" / "example-synthetic-ratings.csv")
    assert len(ratings) == 4 * len(trials) * 2 and ratings["rating"].between(1, 5).all()
    md = (out / "report.md").read_text()
    assert md.startswith("# claysculpt example report [SYNTHETIC RATINGS]")
    assert "SYNTHETIC RATINGS: the human ratings are simulated by analysis.synthetic" in md
    cfg = json.loads((out / "config.json").read_text())
    assert len(cfg["inputs"]["scores"]) == len(trials)
    assert "SYNTHETIC" in (out / "report.html").read_text()
    # the same seed gives the same ratings
    assert main([*args, "--bootstrap", "0", "--force"]) == 0
    assert pd.read_csv(tmp_path / "reports" / "example-synthetic-ratings.csv").equals(ratings)


def test_synthetic_report_needs_scored_trials(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", "--scores", str(tmp_path / "empty"), "--synthetic-raters", "3",
                 "--out", str(tmp_path / "r")]) == 2
    assert "no scores.json" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_synthetic_raters_and_ratings_exclude_each_other(tmp_path, capsys):
    make_inputs(tmp_path, n_raters=1)
    a = tmp_path / "reports" / "a"
    assert main(["report", "--scores", str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(a),
                 "--bootstrap", "0", "--no-figures"]) == 0
    assert main(["report", "--ratings", str(tmp_path / "reports" / "a-synthetic-ratings.csv"), "--scores",
                 str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(tmp_path / "c")]) == 2
    assert "--synthetic-raters" in capsys.readouterr().err and not (tmp_path / "c").exists()
