"""analysis.example: a report from a folder of scored trials; synthetic ratings are labelled as such."""

from __future__ import annotations

import json

import pandas as pd

from analysis import example
from report_inputs import make_inputs


def test_example_with_synthetic_ratings(tmp_path):
    trials, _, _ = make_inputs(tmp_path, n_raters=1)
    out = tmp_path / "reports" / "example"
    assert example.main([str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(out),
                         "--bootstrap", "50", "--no-figures"]) == 0
    ratings = pd.read_csv(tmp_path / "reports" / "example-synthetic-ratings.csv")
    assert len(ratings) == 4 * len(trials) * 2 and ratings["rating"].between(1, 5).all()
    md = (out / "report.md").read_text()
    assert md.startswith("# claysculpt example report [SYNTHETIC RATINGS]")
    assert "SYNTHETIC RATINGS: the human ratings are simulated" in md
    cfg = json.loads((out / "config.json").read_text())
    assert len(cfg["inputs"]["scores"]) == len(trials)
    assert "SYNTHETIC" in (out / "report.html").read_text()
    # the same seed gives the same ratings
    assert example.main([str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(out), "--force",
                         "--bootstrap", "0", "--no-figures"]) == 0
    assert pd.read_csv(tmp_path / "reports" / "example-synthetic-ratings.csv").equals(ratings)


def test_example_needs_scored_trials(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert example.main([str(tmp_path / "empty"), "--synthetic-raters", "3", "--out", str(tmp_path / "r")]) == 2
    assert "no scores.json" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_sculpt_report_makes_the_same_synthetic_report(tmp_path, capsys):
    from pipeline.cli.main import main

    make_inputs(tmp_path, n_raters=1)
    a, b = tmp_path / "reports" / "a", tmp_path / "reports" / "b"
    assert example.main([str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(a), "--bootstrap", "50",
                         "--no-figures"]) == 0
    assert main(["report", "--scores", str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(b),
                 "--bootstrap", "50", "--title", "claysculpt example report",
                 "--no-figures"]) == 0
    assert pd.read_csv(tmp_path / "reports" / "a-synthetic-ratings.csv").equals(
        pd.read_csv(tmp_path / "reports" / "b-synthetic-ratings.csv"))
    for name in ("table2.csv", "welch.json", "alpha.json", "scores.csv"):
        assert (a / name).read_text() == (b / name).read_text(), name
    assert (b / "report.md").read_text().startswith("# claysculpt example report [SYNTHETIC RATINGS]")
    assert main(["report", "--ratings", str(tmp_path / "reports" / "a-synthetic-ratings.csv"), "--scores",
                 str(tmp_path / "trials"), "--synthetic-raters", "4", "--out", str(tmp_path / "c")]) == 2
    assert "--synthetic-raters" in capsys.readouterr().err and not (tmp_path / "c").exists()
