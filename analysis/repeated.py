"""Rater-aware comparisons of two sources' human ratings, beside the paper's Welch tests.

Every rater rates items of both sources, so answers are repeated measures: the Welch tests of the
paper treat each answer as an independent observation. Two analyses that do not:

- **Paired by rater** (per shape, and over all shapes): each rater's mean rating of source a's items
  minus their mean of source b's items; a paired t-test (normal differences) and a Wilcoxon
  signed-rank test (symmetric differences, no normality; zero differences are dropped, Wilcoxon's
  convention) over the raters who rated both. Raters who saw only one source (an incomplete
  design) are left out and counted.
- **Linear mixed model** over all shapes (statsmodels MixedLM, REML): ``rating ~ 1 + a`` with
  crossed random intercepts for rater and item (variance components in one group). The fixed
  effect is a − b on the rating scale; rater leniency and item difficulty are separated from it.
  It treats the 1..5 ratings as interval data with normal residuals: the usual approximation for
  five-point scales with means away from the ends; an ordinal (cumulative link) mixed model is the
  stricter alternative and is not provided here.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .multiple import holm

ALL = "all shapes"


def _rater_differences(df, a: str, b: str):
    """Per rater: mean rating of a's items minus mean of b's items; and how many raters lacked a pair."""
    means = df.groupby(["rater_id", "source"])["rating"].mean().unstack("source")
    if a not in means.columns or b not in means.columns:
        return np.array([]), int(len(means))
    both = means[[a, b]].dropna()
    return (both[a] - both[b]).to_numpy(dtype=float), int(len(means) - len(both))


def paired_test(diffs: np.ndarray, unpaired: int = 0) -> dict:
    """Paired t and Wilcoxon signed-rank over rater differences ``diffs`` (a − b)."""
    from scipy import stats

    n = int(len(diffs))
    out = {"n_raters": n, "raters_without_pair": unpaired, "mean_diff": float(diffs.mean()) if n else None,
           "sd_diff": float(diffs.std(ddof=1)) if n >= 2 else None, "t": None, "df": None, "p_t": None,
           "wilcoxon_w": None, "p_wilcoxon": None, "note": None}
    if n < 2:
        out["note"] = "fewer than 2 raters rated both sources"
        return out
    if np.allclose(diffs, diffs[0]):
        out["note"] = "every rater's difference is the same: no spread to test against"
        return out
    t = stats.ttest_rel(diffs, np.zeros(n))
    out.update(t=float(t.statistic), df=n - 1, p_t=float(t.pvalue))
    nonzero = diffs[diffs != 0]
    if len(nonzero) >= 1:
        w = stats.wilcoxon(nonzero)
        out.update(wilcoxon_w=float(w.statistic), p_wilcoxon=float(w.pvalue))
    else:
        out["note"] = "every difference is zero: Wilcoxon undefined"
    return out


def paired_by_rater(ratings, question: str, a: str, b: str) -> dict:
    """{"pooled": paired_test, "by_shape": {shape: paired_test}} for one question; per-shape p get Holm."""
    df = ratings[(ratings["question"] == question) & ratings["source"].astype(str).isin([a, b])]
    pooled = paired_test(*_rater_differences(df, a, b))
    by_shape = {str(shape): paired_test(*_rater_differences(part, a, b))
                for shape, part in df.groupby("shape", sort=False)}
    for key in ("p_t", "p_wilcoxon"):
        tested = [r for r in by_shape.values() if r[key] is not None]
        for r, adj in zip(tested, holm([r[key] for r in tested]) if tested else []):
            r[f"{key}_holm"] = adj
        for r in by_shape.values():
            r.setdefault(f"{key}_holm", None)
    return {"question": question, "a": a, "b": b, "pooled": pooled, "by_shape": by_shape}


def mixed_model(ratings, question: str, a: str, b: str) -> dict:
    """MixedLM of one question's ratings: a − b with crossed random intercepts for rater and item."""
    import pandas as pd

    df = ratings[(ratings["question"] == question) & ratings["source"].astype(str).isin([a, b])].copy()
    out = {"question": question, "a": a, "b": b, "formula": "rating ~ 1 + is_a",
           "random": "intercepts: rater_id, item_id (crossed variance components)", "method": "REML",
           "n_answers": int(len(df)), "n_raters": int(df["rater_id"].nunique()),
           "n_items": int(df["item_id"].nunique()), "estimate": None, "se": None, "ci_low": None,
           "ci_high": None, "z": None, "p": None, "var_rater": None, "var_item": None, "var_residual": None,
           "converged": None, "warnings": [], "note": None}
    if df["source"].nunique() < 2 or out["n_items"] < 3 or out["n_raters"] < 2:
        out["note"] = "needs both sources, 3 or more items and 2 or more raters"
        return out
    import statsmodels.formula.api as smf

    df = pd.DataFrame({"rating": df["rating"].astype(float).to_numpy(),
                       "is_a": (df["source"].astype(str) == a).astype(float).to_numpy(),
                       "rater_id": df["rater_id"].astype(str).to_numpy(), "item_id": df["item_id"].astype(str).to_numpy(),
                       "group": np.zeros(len(df), dtype=int)})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = smf.mixedlm("rating ~ 1 + is_a", df, groups="group", re_formula="0",
                            vc_formula={"rater": "0 + C(rater_id)", "item": "0 + C(item_id)"})
        try:
            fit = model.fit(reml=True, method="lbfgs")
            if not fit.converged:  # a slower, derivative-free second try
                fit = model.fit(reml=True, method="nm", maxiter=5000)
        except (np.linalg.LinAlgError, ValueError) as e:
            out["note"] = f"the model could not be fitted: {e}"
            return out
    ci = fit.conf_int().loc["is_a"]
    vc = dict(zip(model.exog_vc.names, np.asarray(fit.vcomp, dtype=float)))
    out.update(estimate=float(fit.params["is_a"]), se=_num(fit.bse["is_a"]), ci_low=_num(ci.iloc[0]),
               ci_high=_num(ci.iloc[1]), z=_num(fit.tvalues["is_a"]), p=_num(fit.pvalues["is_a"]),
               var_rater=_num(vc.get("rater")), var_item=_num(vc.get("item")), var_residual=_num(fit.scale),
               converged=bool(fit.converged),
               warnings=sorted({str(w.message).splitlines()[0] for w in caught}))
    return out


def _num(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def repeated_measures(ratings, a: str, b: str, questions) -> dict:
    """{question: {"paired": paired_by_rater, "mixed": mixed_model}} for the questions present."""
    out = {}
    for q in questions:
        if not (ratings["question"] == q).any():
            continue
        out[q] = {"paired": paired_by_rater(ratings, q, a, b), "mixed": mixed_model(ratings, q, a, b)}
    return out
