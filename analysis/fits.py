"""Score-vs-step least-squares lines from the scores.json trajectories (the paper's CLIP-fit figure).

Per source, shape and prompt template, the numbered steps of every trial of that shape are
pooled (evaluation.fits.series_from_rows: sources are never pooled together) and a line score =
slope * step + intercept is fitted by evaluation.fits.fit_line (the one fit of the project: R^2 the
squared Pearson correlation, None when the score is constant). The 'final' entry repeats the last
state and is not fitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evaluation.fits import fit_line


@dataclass
class Fit:
    """A least-squares line score = slope * step + intercept over n points (None where undefined)."""

    metric: str
    source: str
    shape: str
    template: str
    slope: float | None
    intercept: float | None
    r2: float | None
    n: int


def line_terms(fit) -> tuple[float | None, float | None, float | None]:
    """(slope, intercept, r2) of an evaluation.fits.LineFit; all None for no line (None)."""
    return (None, None, None) if fit is None else (fit.slope, fit.intercept, fit.r2)


def least_squares(x, y) -> tuple[float | None, float | None, float | None]:
    """(slope, intercept, r2) of y (N,) on x (N,); all None with fewer than 2 distinct x."""
    return line_terms(fit_line(np.asarray(x, dtype=float), np.asarray(y, dtype=float)))


def series(steps, metric: str) -> list:
    """evaluation.fits.Series of one metric's step rows: one per (source, shape, template), the numbered
    steps of every trial pooled, 'final'-only points kept apart; the paper's shape order first."""
    from evaluation.fits import series_from_rows

    if steps is None or steps.empty:
        return []
    return series_from_rows(steps[steps["metric"] == metric].to_dict("records"))


def compute_fits(steps) -> list[Fit]:
    """Every (metric, source, shape, template) line of the step rows (scores_table.step_rows), through
    evaluation.fits's Series: the same lines `sculpt plot clip-fits` draws."""
    out: list[Fit] = []
    if steps is None or steps.empty:
        return out
    for metric in dict.fromkeys(steps["metric"]):
        for s in series(steps, metric):
            if s.steps:
                out.append(Fit(metric, s.source, s.shape, s.template, *line_terms(s.fit()), n=len(s.steps)))
    return out
