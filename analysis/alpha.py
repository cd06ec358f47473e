"""Krippendorff's alpha per question, units = items, value domain 1..5 given explicitly.

The point estimate is ``krippendorff.alpha``. Beside it is a small, obviously-correct reference
of the same quantities (coincidence matrix, difference function, D_o and D_e), which the
Hayes & Krippendorff bootstrap needs and which the tests compare against the package.
Letters: R raters, U units, V values in the domain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.errors import InputError
from pipeline.trial.ratings import SCALE

LEVELS = ("nominal", "ordinal", "interval", "ratio")
DOMAIN = SCALE  # the value domain, given explicitly (pipeline.trial.ratings)


def check_level(level: str) -> str:
    """``level`` if it is a known level of measurement, else an InputError listing the valid ones."""
    if level not in LEVELS:
        raise InputError(f"unknown level of measurement {level!r}. Available: {', '.join(LEVELS)}")
    return level


@dataclass
class Reliability:
    """A raters x units matrix for one question: (R, U) float, NaN where a rater did not answer."""

    matrix: np.ndarray
    raters: list[str]
    units: list[str]


def reliability_matrix(ratings, question: str | None = None) -> Reliability:
    """(R, U) matrix of ``rating`` from a validated ratings DataFrame, one question (or all rows)."""
    df = ratings if question is None else ratings[ratings["question"] == question]
    wide = df.pivot(index="rater_id", columns="item_id", values="rating")
    wide = wide.sort_index(axis=0).sort_index(axis=1)
    return Reliability(wide.to_numpy(dtype=float), [str(r) for r in wide.index], [str(u) for u in wide.columns])


def value_counts(matrix: np.ndarray, domain=DOMAIN) -> np.ndarray:
    """(U, V) counts: how many raters gave each value of ``domain`` to each unit."""
    m = np.asarray(matrix, dtype=float)
    return np.stack([(m == v).sum(axis=0) for v in domain], axis=1).astype(float)


def coincidences(matrix: np.ndarray, domain=DOMAIN) -> np.ndarray:
    """(V, V) observed coincidence matrix o_ck = sum_u (number of c-k pairs in u) / (m_u - 1).

    Units with fewer than two values are not pairable and contribute nothing.
    """
    counts = value_counts(matrix, domain)
    m_u = counts.sum(axis=1)
    o = np.zeros((len(domain), len(domain)))
    for n_u, m in zip(counts, m_u):
        if m < 2:
            continue
        o += (np.outer(n_u, n_u) - np.diag(n_u)) / (m - 1)
    return o


def differences(level: str, n_c: np.ndarray, domain=DOMAIN) -> np.ndarray:
    """(V, V) squared difference function delta^2_ck for ``level`` (n_c: pairable values per value)."""
    check_level(level)
    v = np.asarray(domain, dtype=float)
    c, k = np.meshgrid(np.arange(len(v)), np.arange(len(v)), indexing="ij")
    if level == "nominal":
        return (c != k).astype(float)
    if level == "interval":
        return (v[c] - v[k]) ** 2
    if level == "ratio":
        s = v[c] + v[k]
        return np.divide((v[c] - v[k]) ** 2, s ** 2, out=np.zeros_like(s), where=s != 0)
    lo, hi = np.minimum(c, k), np.maximum(c, k)
    cum = np.concatenate([[0.0], np.cumsum(n_c)])
    between = cum[hi + 1] - cum[lo]
    return (between - (n_c[c] + n_c[k]) / 2.0) ** 2


@dataclass
class AlphaParts:
    """What alpha is made of: o (V, V), n_c (V,), n.., delta (V, V), per-pair D_o and D_e, alpha."""

    o: np.ndarray
    n_c: np.ndarray
    n_total: float
    delta: np.ndarray
    d_o: float
    d_e: float
    alpha: float


def alpha_parts(matrix: np.ndarray, level: str, domain=DOMAIN) -> AlphaParts:
    """Reference computation of alpha = 1 - D_o / D_e from the coincidence matrix."""
    o = coincidences(matrix, domain)
    n_c = o.sum(axis=0)
    n = float(n_c.sum())
    delta = differences(level, n_c, domain)
    if n < 2:
        return AlphaParts(o, n_c, n, delta, float("nan"), float("nan"), float("nan"))
    d_o = float((o * delta).sum() / n)
    e = (np.outer(n_c, n_c) - np.diag(n_c)) / (n - 1)
    d_e = float((e * delta).sum() / n)
    a = 1.0 - d_o / d_e if d_e > 0 else float("nan")
    return AlphaParts(o, n_c, n, delta, d_o, d_e, a)


def krippendorff_alpha(matrix: np.ndarray, level: str, domain=DOMAIN) -> float:
    """alpha from the krippendorff package, value_domain given explicitly; NaN when undefined."""
    import krippendorff

    check_level(level)
    m = np.asarray(matrix, dtype=float)
    parts = alpha_parts(m, level, domain)
    if not np.isfinite(parts.d_e) or parts.d_e <= 0:  # fewer than 2 pairable values, or no variation
        return float("nan")
    return float(krippendorff.alpha(reliability_data=m, level_of_measurement=level, value_domain=list(domain)))


def counts_summary(matrix: np.ndarray) -> dict:
    """n raters (with at least one answer), n units (items with any answer), pairable units and values."""
    m = np.asarray(matrix, dtype=float)
    answered = ~np.isnan(m)
    m_u = answered.sum(axis=0)
    pairable = m_u >= 2
    return {
        "n_raters": int(answered.any(axis=1).sum()),
        "n_units": int((m_u > 0).sum()),
        "n_pairable_units": int(pairable.sum()),
        "n_values": int(answered.sum()),
        "n_pairable_values": int(m_u[pairable].sum()),
    }
