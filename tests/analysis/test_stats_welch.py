"""Welch's t-test against scipy, Hedges' g by hand, and the CLI over a CSV table."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.welch import welch, welch_table
from pipeline.cli.main import main


@pytest.mark.parametrize("seed", range(5))
def test_welch_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(0.3, 0.02, size=rng.integers(3, 30))
    b = rng.normal(0.29, 0.05, size=rng.integers(3, 30))
    r = welch(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert r.t == pytest.approx(ref.statistic, rel=1e-10)
    assert r.p == pytest.approx(ref.pvalue, rel=1e-9)
    assert r.df == pytest.approx(ref.df, rel=1e-10)
    lo, hi = ref.confidence_interval(0.95)
    assert (r.diff_low, r.diff_high) == (pytest.approx(lo, rel=1e-9), pytest.approx(hi, rel=1e-9))
    assert r.n_a == len(a) and r.std_a == pytest.approx(a.std(ddof=1))


def test_hedges_g_by_hand():
    a = [4.0, 5.0, 3.0, 4.0, 5.0]  # mean 4.2, sample var 0.7
    b = [2.0, 3.0, 2.0, 1.0]  # mean 2.0, sample var 2/3
    pooled = math.sqrt((4 * 0.7 + 3 * (2 / 3)) / 7)
    j = 1 - 3 / (4 * 9 - 9)
    r = welch(a, b)
    assert r.hedges_g == pytest.approx(j * (4.2 - 2.0) / pooled, rel=1e-12)
    assert r.diff == pytest.approx(2.2)


def test_degenerate_groups_are_reported_not_crashed():
    r = welch([1.0], [2.0, 3.0])
    assert r.t is None and r.note
    r = welch([2.0, 2.0], [3.0, 3.0])
    assert r.t is None and r.p is None and "zero variance" in r.note


def test_welch_table_pooled_and_by_shape():
    rng = np.random.default_rng(1)
    rows = []
    for shape in ("X", "line"):
        for source, mu in (("oracle", 4.0), ("pipeline", 2.5)):
            for v in np.clip(np.rint(rng.normal(mu, 1, 20)), 1, 5):
                rows.append({"shape": shape, "source": source, "rating": str(int(v))})
    df = pd.DataFrame(rows)
    res = welch_table(df, value="rating", between="source", by="shape")
    # one sign everywhere: pipeline - oracle, as the report states it (the CLI once gave oracle - pipeline)
    assert res["levels"] == ["pipeline", "oracle"] and res["difference"] == "pipeline - oracle"
    vals = df["rating"].astype(float)
    ref = stats.ttest_ind(vals[df.source == "pipeline"], vals[df.source == "oracle"], equal_var=False)
    assert res["pooled"]["t"] == pytest.approx(ref.statistic) and res["pooled"]["t"] < 0
    sub = df[df["shape"] == "line"]
    v = sub["rating"].astype(float)
    ref = stats.ttest_ind(v[sub.source == "pipeline"], v[sub.source == "oracle"], equal_var=False)
    assert res["by_level"]["line"]["p"] == pytest.approx(ref.pvalue)
    assert res["by_level"]["X"]["n_a"] == 20


def test_welch_cli_on_a_scores_table(tmp_path, capsys):
    rng = np.random.default_rng(4)
    df = pd.DataFrame({"trial": [f"t{i}" for i in range(12)], "shape": ["X", "line"] * 6,
                       "source": ["pipeline"] * 6 + ["oracle"] * 6, "clip": rng.normal(0.28, 0.01, 12)})
    df.loc[3, "clip"] = np.nan  # a missing score is skipped
    path = tmp_path / "scores.csv"
    df.to_csv(path, index=False)
    assert main(["stats", "welch", str(path), "--value", "clip", "--between", "source", "--by", "shape",
                 "--levels", "pipeline,oracle"]) == 0
    out = json.loads(capsys.readouterr().out)
    res = out["results"]
    a = df.loc[df.source == "pipeline", "clip"].dropna()
    b = df.loc[df.source == "oracle", "clip"]
    ref = stats.ttest_ind(a, b, equal_var=False)
    assert res["pooled"]["t"] == pytest.approx(ref.statistic)
    assert res["pooled"]["n_a"] == 5 and res["difference"] == "pipeline - oracle"
    assert set(res["by_level"]) == {"X", "line"}
    assert out["config"]["value"] == "clip"


def test_welch_cli_where_filter_on_ratings(tmp_path, capsys):
    rows = ["rater_id,item_id,question,rating,shape,source"]
    for r in range(6):
        rows += [f"r{r},a,prompt,{4 + r % 2},X,oracle", f"r{r},b,prompt,{1 + r % 3},X,pipeline",
                 f"r{r},a,quality,3,X,oracle", f"r{r},b,quality,{2 + r % 2},X,pipeline"]
    path = tmp_path / "ratings.csv"
    path.write_text("\n".join(rows) + "\n")
    assert main(["stats", "welch", str(path), "--value", "rating", "--between", "source",
                 "--where", "question=prompt"]) == 0
    res = json.loads(capsys.readouterr().out)["results"]["pooled"]
    ref = stats.ttest_ind([1, 2, 3, 1, 2, 3], [4, 5, 4, 5, 4, 5], equal_var=False)  # pipeline - oracle
    assert res["t"] == pytest.approx(ref.statistic) and res["t"] < 0 and res["n_a"] == 6


def test_the_cli_and_the_report_give_the_same_sign(tmp_path, capsys):
    from pipeline.trial.ratings import source_order

    assert source_order(["oracle", "zeta", "human", "pipeline", "alpha"]) == [
        "pipeline", "oracle", "human", "alpha", "zeta"]
    path = tmp_path / "scores.csv"
    pd.DataFrame({"shape": ["X"] * 4, "source": ["oracle", "oracle", "pipeline", "pipeline"],
                  "clip": [0.30, 0.31, 0.25, 0.26]}).to_csv(path, index=False)
    assert main(["stats", "welch", str(path), "--value", "clip", "--between", "source"]) == 0
    res = json.loads(capsys.readouterr().out)["results"]
    assert res["difference"] == "pipeline - oracle" and res["pooled"]["diff"] == pytest.approx(-0.05)


def test_a_negative_seed_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "r.csv"
    path.write_text("rater_id,item_id,question,rating\nr1,a,prompt,3\nr2,a,prompt,4\n")
    assert main(["stats", "alpha", str(path), "--seed", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed" in err[0] and "-1" in err[0]
