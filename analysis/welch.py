"""Welch's unequal-variance t-test with the mean difference's interval and Hedges' g.

For groups a and b (difference = mean_a - mean_b, sample standard deviations, ddof=1):
- t = (m_a - m_b) / se, se = sqrt(s_a^2 / n_a + s_b^2 / n_b); two-sided p from Student's t.
- Welch-Satterthwaite df = se^4 / ((s_a^2/n_a)^2/(n_a-1) + (s_b^2/n_b)^2/(n_b-1)).
- CI of the difference: diff +- t_{(1+ci)/2, df} se.
- Hedges' g = J d, d = diff / s_pooled, s_pooled = sqrt(((n_a-1) s_a^2 + (n_b-1) s_b^2) / (n_a+n_b-2)),
  J = 1 - 3 / (4 (n_a + n_b) - 9).
Undefined quantities (a group under 2 values, zero variance) are None, with a ``note``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.common.errors import InputError
from pipeline.trial.ratings import source_order


@dataclass
class WelchResult:
    """One Welch test of ``value`` between two levels ``a`` and ``b``."""

    a: str
    b: str
    n_a: int
    n_b: int
    mean_a: float | None
    mean_b: float | None
    std_a: float | None
    std_b: float | None
    diff: float | None
    ci: float
    diff_low: float | None
    diff_high: float | None
    t: float | None
    df: float | None
    p: float | None
    hedges_g: float | None
    note: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def _f(x) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def welch(a, b, *, labels: tuple[str, str] = ("a", "b"), ci: float = 0.95) -> WelchResult:
    """Welch's t-test of samples ``a`` (N_a,) and ``b`` (N_b,); NaNs are dropped."""
    from scipy import stats

    if not 0 < ci < 1:
        raise InputError("the confidence level must be between 0 and 1", field="--ci", value=ci)
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    n1, n2 = len(x), len(y)
    m1 = x.mean() if n1 else None
    m2 = y.mean() if n2 else None
    s1 = x.std(ddof=1) if n1 >= 2 else None
    s2 = y.std(ddof=1) if n2 >= 2 else None
    out = WelchResult(labels[0], labels[1], n1, n2, _f(m1), _f(m2), _f(s1), _f(s2),
                      _f(m1 - m2) if n1 and n2 else None, ci, None, None, None, None, None, None)
    if n1 < 2 or n2 < 2:
        out.note = "each group needs at least 2 values"
        return out
    v1, v2 = s1 ** 2 / n1, s2 ** 2 / n2
    se = math.sqrt(v1 + v2)
    pooled = math.sqrt(((n1 - 1) * s1 ** 2 + (n2 - 1) * s2 ** 2) / (n1 + n2 - 2))
    if pooled > 0:
        j = 1 - 3 / (4 * (n1 + n2) - 9)
        out.hedges_g = float(j * (m1 - m2) / pooled)
    if se == 0:
        out.note = "both groups have zero variance: t is undefined"
        return out
    t = (m1 - m2) / se
    df = (v1 + v2) ** 2 / (v1 ** 2 / (n1 - 1) + v2 ** 2 / (n2 - 1))
    p = 2 * stats.t.sf(abs(t), df)
    half = stats.t.ppf((1 + ci) / 2, df) * se
    out.t, out.df, out.p = float(t), float(df), float(p)
    out.diff_low, out.diff_high = float(m1 - m2 - half), float(m1 - m2 + half)
    return out


def group_levels(df, column: str, path: str, levels: list[str] | None) -> list[str]:
    """The two levels of ``column``: ``levels`` if given (each must occur), else exactly the two present,
    in the contract's source order (pipeline.trial.ratings.source_order: pipeline before oracle).

    A third level (without ``levels``) is an InputError naming the row where it first occurs.
    """
    from .ratings import where

    if column not in df.columns:
        raise where(path, "header row", column, f"no such column (found: {', '.join(map(str, df.columns))})")
    values = df[column].astype(str).tolist()
    if levels is not None:
        if len(levels) != 2 or levels[0] == levels[1]:
            raise InputError("--levels needs two different levels, e.g. --levels oracle,pipeline",
                             field="--levels", value=",".join(levels))
        for lv in levels:
            if lv not in values:
                raise where(path, "all rows", column, f"level {lv!r} of --levels does not occur "
                                                      f"(found: {', '.join(sorted(set(values)))})")
        return list(levels)
    seen: list[str] = []
    for idx, v in zip(df.index, values):
        n = int(idx) + 1
        if v not in seen:
            seen.append(v)
            if len(seen) == 3:
                raise where(path, n, column, f"a third level {v!r} (after {seen[0]!r}, {seen[1]!r}); "
                                             f"pick two with --levels A,B")
    if len(seen) < 2:
        raise where(path, "all rows", column, f"needs two levels to compare, found {seen}")
    return source_order(seen)  # pipeline before oracle: the difference is pipeline - oracle, as in the report


def welch_table(df, *, value: str, between: str, by: str | None = None, levels: list[str] | None = None,
                ci: float = 0.95, path: str = "table") -> dict:
    """Welch tests of ``value`` between the two levels of ``between``, pooled and per level of ``by``.

    ``df`` is a DataFrame of strings or numbers; ``value`` cells must be numbers (blank = missing, left
    out and counted in "missing"; a word such as 'nan' is an error). Rows are named in errors as
    ``index + 1`` (the data row of the file ``df`` was read from). Returns {"value", "between", "by",
    "levels", "difference", "missing", "pooled": {...}, "by_level": {level: {...}}}.
    """
    from .ratings import where

    lv = group_levels(df, between, path, levels)
    if value not in df.columns:
        raise where(path, "header row", value, f"no such column (found: {', '.join(map(str, df.columns))})")
    if by is not None and by not in df.columns:
        raise where(path, "header row", by, f"no such column (found: {', '.join(map(str, df.columns))})")
    nums = []
    for idx, v in zip(df.index, df[value].tolist()):
        n = int(idx) + 1
        if isinstance(v, str):
            v = v.strip()
            if v == "":
                nums.append(np.nan)
                continue
            if v.lower().lstrip("+-") in ("nan", "inf", "infinity"):  # missing is blank, never a word
                raise where(path, n, value, f"{v!r} is not a number (leave a missing value blank)")
            try:
                v = float(v)
            except ValueError:
                raise where(path, n, value, f"{v!r} is not a number") from None
        if v is None:
            v = np.nan
        if not (isinstance(v, (int, float, np.number)) and not isinstance(v, bool)) or np.isinf(v):
            raise where(path, n, value, f"{v!r} is not a number")
        nums.append(float(v))
    vals = np.asarray(nums)
    groups = df[between].astype(str).to_numpy()

    def test(mask) -> dict:
        a = vals[mask & (groups == lv[0])]
        b = vals[mask & (groups == lv[1])]
        return welch(a, b, labels=(lv[0], lv[1]), ci=ci).to_dict()

    everything = np.ones(len(df), dtype=bool)
    out = {"value": value, "between": between, "by": by, "levels": lv,
           "difference": f"{lv[0]} - {lv[1]}", "missing": int(np.isnan(vals).sum()),  # blank cells, left out
           "pooled": test(everything), "by_level": {}}
    if by is not None:
        keys = df[by].astype(str).to_numpy()
        for level in sorted(set(keys)):
            out["by_level"][level] = test(keys == level)
    return out
