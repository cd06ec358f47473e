"""Rater-aware comparisons: paired tests over raters against scipy on hand-made rater means, the mixed
model's estimate on a balanced design (the raw mean difference) and its variance components on a
simulation with known ones, and the report's section."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.repeated import mixed_model, paired_by_rater, paired_test
from pipeline.cli.main import main

SHAPES = ("X", "line", "flower")


def simulate(raters=25, items_per=2, seed=0, effect=-0.6, sd_rater=0.7, sd_item=0.3, sd_noise=0.75,
             rounded=True) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    item_effect = {}
    rows = []
    for r in range(raters):
        lenient = rng.normal(0, sd_rater)
        for shape in SHAPES:
            for source in ("pipeline", "oracle"):
                for k in range(items_per):
                    item = f"{source}-{shape}-{k}"
                    item_effect.setdefault(item, rng.normal(0, sd_item))
                    y = 3.2 + (effect if source == "pipeline" else 0) + lenient + item_effect[item] + \
                        rng.normal(0, sd_noise)
                    rows.append([f"r{r}", item, "prompt", int(np.clip(round(y), 1, 5)) if rounded else y,
                                 shape, source])
    return pd.DataFrame(rows, columns=["rater_id", "item_id", "question", "rating", "shape", "source"])


def test_paired_tests_match_scipy_on_rater_means():
    df = simulate()
    res = paired_by_rater(df, "prompt", "pipeline", "oracle")
    sub = df[df["shape"] == "line"]
    means = sub.groupby(["rater_id", "source"])["rating"].mean().unstack()
    diffs = (means["pipeline"] - means["oracle"]).to_numpy()
    r = res["by_shape"]["line"]
    ref_t = stats.ttest_rel(means["pipeline"], means["oracle"])
    assert r["n_raters"] == 25 and r["mean_diff"] == pytest.approx(diffs.mean(), abs=1e-12)
    assert r["t"] == pytest.approx(ref_t.statistic, rel=1e-12) and r["p_t"] == pytest.approx(ref_t.pvalue, rel=1e-10)
    ref_w = stats.wilcoxon(diffs[diffs != 0])
    assert r["p_wilcoxon"] == pytest.approx(ref_w.pvalue, rel=1e-10)
    ps = [res["by_shape"][s]["p_t"] for s in SHAPES]
    from analysis.multiple import holm

    assert [res["by_shape"][s]["p_t_holm"] for s in SHAPES] == pytest.approx(holm(ps))


def test_raters_without_both_sources_are_counted_not_paired():
    df = simulate(raters=6)
    df = df[~((df["rater_id"] == "r0") & (df["source"] == "oracle"))]
    r = paired_by_rater(df, "prompt", "pipeline", "oracle")["pooled"]
    assert (r["n_raters"], r["raters_without_pair"]) == (5, 1)
    assert paired_test(np.array([0.5]))["note"] == "fewer than 2 raters rated both sources"
    assert paired_test(np.array([0.5, 0.5, 0.5]))["p_t"] is None


def test_mixed_model_estimate_is_the_mean_difference_on_a_balanced_design():
    df = simulate(seed=3)
    m = mixed_model(df, "prompt", "pipeline", "oracle")
    raw = df[df.source == "pipeline"]["rating"].mean() - df[df.source == "oracle"]["rating"].mean()
    assert m["converged"] and m["estimate"] == pytest.approx(raw, abs=1e-6)
    assert m["ci_low"] < m["estimate"] < m["ci_high"] and 0 < m["p"] < 1 and m["se"] > 0
    assert (m["n_raters"], m["n_items"], m["n_answers"]) == (25, 12, 25 * 12)


def test_mixed_model_recovers_known_variance_components():
    df = simulate(raters=60, items_per=8, seed=5, sd_rater=0.8, sd_item=0.4, sd_noise=0.5, rounded=False)
    m = mixed_model(df, "prompt", "pipeline", "oracle")
    assert m["estimate"] == pytest.approx(-0.6, abs=0.25)
    assert m["var_rater"] == pytest.approx(0.64, rel=0.35)
    assert m["var_item"] == pytest.approx(0.16, rel=0.5)
    assert m["var_residual"] == pytest.approx(0.25, rel=0.1)


def test_report_has_the_repeated_measures_and_both_alpha_intervals(tmp_path):
    df = simulate(raters=8, seed=1)
    quality = df.assign(question="quality")
    path = tmp_path / "ratings.csv"
    pd.concat([df, quality]).to_csv(path, index=False)
    out = tmp_path / "report"
    assert main(["report", "--ratings", str(path), "--out", str(out), "--bootstrap", "200", "--no-figures"]) == 0
    rep = json.loads((out / "repeated.json").read_text())
    assert set(rep) == {"prompt", "quality"} and set(rep["prompt"]["paired"]["by_shape"]) == set(SHAPES)
    assert rep["prompt"]["mixed"]["converged"] is True
    md = (out / "report.md").read_text()
    assert "## Rater-aware comparisons (beyond the paper)" in md and "### Linear mixed model, all shapes" in md
    alpha = json.loads((out / "alpha.json").read_text())
    both = alpha["prompt"]["bootstraps"]
    assert set(both) == {"hayes-krippendorff", "units"} and alpha["prompt"]["bootstrap"] == both["hayes-krippendorff"]
    assert "| CI Hayes–Krippendorff | CI unit resampling |" in md
