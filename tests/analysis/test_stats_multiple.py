"""Holm and Benjamini-Hochberg adjustments (analysis.multiple) against hand-computed values (R's
p.adjust gives the same), and the report's welch.json carrying them for every per-shape test."""

from __future__ import annotations

import json

import pytest

from analysis.multiple import adjust_welch_family, benjamini_hochberg, holm
from pipeline.cli.main import main
from report_inputs import make_inputs

P = [0.01, 0.04, 0.03, 0.005]


def test_holm_steps_down_and_stays_monotone():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 = 0.02, 0.03, 0.06, 0.04 -> running max 0.06
    assert holm(P) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])  # capped at 1


def test_bh_steps_up():
    # sorted p * 4 / rank = 0.02, 0.02, 0.04, 0.04 -> running min from the top
    assert benjamini_hochberg(P) == pytest.approx([0.02, 0.04, 0.04, 0.02])
    assert benjamini_hochberg([0.2]) == [0.2]
    with pytest.raises(ValueError):
        holm([0.1, 1.5])


def test_adjustment_is_over_every_per_shape_test_and_skips_missing_p():
    res = {"A": {"by_level": {"X": {"p": 0.01}, "line": {"p": None}}},
           "B": {"by_level": {"X": {"p": 0.04}, "line": {"p": 0.03}}}}
    adjust_welch_family(res)
    assert res["A"]["by_level"]["X"]["p_holm"] == pytest.approx(0.03)
    assert res["A"]["by_level"]["line"]["p_holm"] is None
    assert res["B"]["multiple_comparisons"]["tests"] == 3


def test_the_report_gives_adjusted_p_next_to_raw_p(tmp_path, capsys):
    trials, ratings, _ = make_inputs(tmp_path)
    out = tmp_path / "r"
    assert main(["report", "--ratings", str(ratings), "--scores", *trials, "--out", str(out), "--bootstrap", "0",
                 "--no-figures"]) == 0
    welch = json.loads((out / "welch.json").read_text())
    rows = [r for res in welch.values() for r in res["by_level"].values() if r["p"] is not None]
    assert rows and all(r["p_holm"] >= r["p"] and r["p_bh"] >= r["p"] for r in rows)
    assert "p Holm" in (out / "welch.md").read_text() and "Benjamini-Hochberg" in (out / "report.md").read_text()


def test_the_welch_command_adjusts_its_per_level_tests(tmp_path, capsys):
    import pandas as pd

    path = tmp_path / "scores.csv"
    rows = [{"shape": s, "source": src, "clip": 0.3 + 0.01 * i + (0.02 if src == "oracle" else 0)}
            for s in ("X", "line", "flower") for src in ("pipeline", "oracle") for i in range(4)]
    pd.DataFrame(rows).to_csv(path, index=False)
    assert main(["stats", "welch", str(path), "--value", "clip", "--between", "source", "--by", "shape"]) == 0
    res = json.loads(capsys.readouterr().out)["results"]
    ps = [r["p"] for r in res["by_level"].values()]
    assert [r["p_holm"] for r in res["by_level"].values()] == pytest.approx(holm(ps))
    assert res["multiple_comparisons"]["tests"] == 3 and res["pooled"].get("p_holm") is None
