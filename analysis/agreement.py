"""Krippendorff's alpha per question of a ratings table, each with its bootstrap interval."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.common.errors import InputError
from pipeline.trial.ratings import QUESTIONS

from . import alpha as alpha_mod
from . import bootstrap as boot_mod


@dataclass
class AlphaConfig:
    """How alpha and its interval are computed."""

    level: str = "ordinal"  # level of measurement: nominal, ordinal, interval, ratio
    bootstrap: int = 1000  # resamples; 0 skips the interval
    method: str = "hayes-krippendorff"  # or 'units'
    seed: int = 0  # seed of the bootstrap
    ci: float = 0.95  # confidence level

    def check(self) -> "AlphaConfig":
        """Raise InputError for an unknown level or method, a negative resample count, a confidence
        level outside (0, 1), a negative seed."""
        alpha_mod.check_level(self.level)
        boot_mod.check_method(self.method)
        if self.bootstrap < 0:
            raise InputError("must be 0 (skip) or a positive number of resamples", field="--bootstrap",
                             value=self.bootstrap)
        if not 0 < self.ci < 1:
            raise InputError("the confidence level must be between 0 and 1", field="--ci", value=self.ci)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError("the seed must be an integer, 0 or more", field="--seed", value=self.seed)
        return self


def alpha_by_question(ratings, cfg: AlphaConfig, questions=QUESTIONS, *, every_method: bool = False) -> dict:
    """{question: {"alpha", "level", "value_domain", counts..., "bootstrap": {...}|None}} for those present.

    ``ratings`` is a validated ratings DataFrame; units are items, raters are rater_id. ``bootstrap``
    is the interval of ``cfg.method``; with ``every_method`` ``bootstraps`` holds one per method
    ({method: {...}}, the same seed and resamples), for reading the intervals side by side.
    """
    cfg.check()
    out = {}
    for q in questions:
        if not (ratings["question"] == q).any():
            continue
        rel = alpha_mod.reliability_matrix(ratings, q)
        a = alpha_mod.krippendorff_alpha(rel.matrix, cfg.level)
        res = {"question": q, "level": cfg.level, "value_domain": list(alpha_mod.DOMAIN),
               "alpha": a if np.isfinite(a) else None, **alpha_mod.counts_summary(rel.matrix), "bootstrap": None}
        if not np.isfinite(a):
            res["note"] = "alpha is undefined: fewer than 2 pairable values or no variation in the ratings"
        elif cfg.bootstrap > 0:
            methods = boot_mod.METHODS if every_method else (cfg.method,)
            runs = {m: _interval(rel.matrix, cfg, m, res["n_raters"]) for m in methods}
            res["bootstrap"] = runs[cfg.method]
            if every_method:
                res["bootstraps"] = runs
        out[q] = res
    return out


def _interval(matrix, cfg: AlphaConfig, method: str, n_raters: int) -> dict:
    kw = {"resamples": cfg.bootstrap, "seed": cfg.seed, "ci": cfg.ci}
    if method == "hayes-krippendorff":
        kw["n_raters"] = n_raters
    return boot_mod.bootstrap(matrix, cfg.level, method=method, **kw).to_dict()
