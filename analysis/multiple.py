"""Multiple-comparison adjustments of a family of p-values: Holm (family-wise error) and
Benjamini-Hochberg (false discovery rate), as R's p.adjust computes them.

The report's family is every per-shape Welch test it reports (each measure x each shape): those are
the tests a reader scans for "which shapes differ". The pooled test of each measure is its own
question and is left as it is.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

FAMILY = "every per-shape Welch test of the report (each measure x each shape)"


def _check(p: Sequence[float]) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.ndim != 1 or np.any(np.isnan(a)) or np.any((a < 0) | (a > 1)):
        raise ValueError(f"p-values must be a 1-D sequence in [0, 1], got {p!r}")
    return a


def holm(p: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (same order as ``p``)."""
    a = _check(p)
    m = len(a)
    order = np.argsort(a, kind="stable")
    adj = np.maximum.accumulate((m - np.arange(m)) * a[order])
    out = np.empty(m)
    out[order] = np.minimum(adj, 1.0)
    return out.tolist()


def benjamini_hochberg(p: Sequence[float]) -> list[float]:
    """Benjamini-Hochberg step-up adjusted p-values (q-values; same order as ``p``)."""
    a = _check(p)
    m = len(a)
    order = np.argsort(a, kind="stable")
    scaled = a[order] * m / np.arange(1, m + 1)
    adj = np.minimum.accumulate(scaled[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(adj, 1.0)
    return out.tolist()


def adjust_welch_family(results: dict, family: str = FAMILY) -> dict:
    """Add ``p_holm`` and ``p_bh`` to every per-shape entry of ``results`` ({measure: welch_table}),
    adjusted over all of them together; entries without a p get None. Each table gets
    ``multiple_comparisons`` saying what the family was. Returns ``results``."""
    entries = [r for res in results.values() for r in res["by_level"].values()]
    tested = [r for r in entries if r.get("p") is not None]
    holm_p = holm([r["p"] for r in tested]) if tested else []
    bh_p = benjamini_hochberg([r["p"] for r in tested]) if tested else []
    for r in entries:
        r["p_holm"] = r["p_bh"] = None
    for r, h, b in zip(tested, holm_p, bh_p):
        r["p_holm"], r["p_bh"] = h, b
    for res in results.values():
        res["multiple_comparisons"] = {"family": family, "tests": len(tested), "methods": ["holm", "bh"]}
    return results
