"""Score-vs-step least-squares lines (paper, 'Analysis of CLIP Scores'): per trajectory and template,
and per source, shape and template with the points of many trajectories pooled, as the paper's figure.

This is the one fit of the project and the one grouping of its points: ``sculpt score`` writes each
trial's lines (``trial_fits``), ``sculpt plot clip-fits`` pools every trial's points into one line per
source, shape and template (``series_of``, ``pooled_fits``) and draws them (evaluation.plots), and
the report's fits use ``fit_line`` (analysis.fits). Sources are never pooled together: a pipeline
trial and an oracle trial of one shape give two lines.

Only numbered steps enter a fit (the 'final' entry repeats the last state's image and is left out).
R^2 is the squared Pearson correlation, as scipy.stats.linregress reports it; for a constant score it
is undefined (0 / 0) and is None.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from pipeline.trial.ratings import shape_order, source_label, source_order

from .metrics import METRICS as _RECORDS

METRICS = _RECORDS.trajectory_names()  # the metrics scored at every step
DEFAULT_SOURCE = "pipeline"  # the source of a scores.json that names none (as pipeline.trial.TrialReader)


@dataclass
class LineFit:
    """A least-squares line y = slope * x + intercept over n points."""

    slope: float
    intercept: float
    r2: float | None  # None for a constant score
    n: int


def fit_line(x: Sequence[float], y: Sequence[float]) -> LineFit | None:
    """Least squares of ``y`` (n,) on ``x`` (n,); None when n < 2 or x is constant."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be equal-length 1-D arrays, got {x.shape} and {y.shape}")
    n = len(x)
    if n < 2:
        return None
    dx, dy = x - x.mean(), y - y.mean()
    sxx, syy, sxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    if sxx == 0:
        return None
    slope = sxy / sxx
    intercept = float(y.mean() - slope * x.mean())
    r2 = None if syy == 0 else min(1.0, sxy * sxy / (sxx * syy))
    return LineFit(slope, intercept, r2, n)


def source_of(scores: Mapping) -> str:
    """The trial source of a scores.json dict ('pipeline' where it names none)."""
    return str(scores.get("source") or DEFAULT_SOURCE)


def step_points(block: dict, template: str) -> tuple[list[int], list[float]]:
    """(steps, scores) of one template from a scores.json 'clip' or 'pointclip' block."""
    xs, ys = [], []
    for entry in block.get("steps", []) if block else []:
        if entry.get("step") == "final" or not isinstance(entry.get("step"), int):
            continue
        v = entry.get("scores", {}).get(template)
        if v is not None and math.isfinite(v):
            xs.append(entry["step"])
            ys.append(float(v))
    return xs, ys


def trial_fits(scores: dict) -> list[dict]:
    """scores.json's 'fits': one line per metric and template over the trial's steps (with its source)."""
    out = []
    for metric in METRICS:
        block = scores.get(metric) or {}
        if not block.get("available"):
            continue
        for template in block.get("templates", []):
            fit = fit_line(*step_points(block, template))
            if fit is not None:
                out.append({"metric": metric, "source": source_of(scores), "template": template, **asdict(fit)})
    return out


@dataclass
class Series:
    """The points of one line: every trajectory of one source and shape, one template, pooled.

    steps/scores: the numbered steps (fitted); final_steps/final_scores: trajectories known only by
    their final state (drawn, not fitted); trajectories: how many trials gave points."""

    source: str
    shape: str
    template: str
    steps: list[float] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    trajectories: int = 0
    final_steps: list[float] = field(default_factory=list)
    final_scores: list[float] = field(default_factory=list)

    @property
    def key(self) -> tuple[str, str, str]:
        return self.source, self.shape, self.template

    def fit(self) -> LineFit | None:
        return fit_line(self.steps, self.scores)

    def record(self, metric: str, fit: LineFit | None = None, labels: dict | None = None) -> dict:
        """The JSON/CSV record of this line (slope, intercept and r2 None where there is no line)."""
        fit = self.fit() if fit is None else fit
        terms = asdict(fit) if fit is not None else {"slope": None, "intercept": None, "r2": None,
                                                     "n": len(self.steps)}
        return {"metric": metric, "source": self.source, "source_label": source_label(self.source, labels),
                "shape": self.shape, "template": self.template, "trajectories": self.trajectories, **terms}


def order_series(series: Iterable[Series]) -> list[Series]:
    """Shapes in the paper's order first (pipeline.trial.ratings.shape_order), then sources in the
    project's order (pipeline, oracle, human, others), then templates as first seen."""
    series = list(series)
    shapes = shape_order(s.shape for s in series)
    sources = source_order(s.source for s in series)
    templates = list(dict.fromkeys(s.template for s in series))
    return sorted(series, key=lambda s: (shapes.index(s.shape), sources.index(s.source),
                                         templates.index(s.template)))


def series_of(trials: Iterable[dict], metric: str, *, templates: Sequence[str] | None = None,
              sources: Sequence[str] | None = None) -> list[Series]:
    """One Series per (source, shape, template) of scores.json dicts, every trial's numbered steps pooled
    (order_series). ``templates`` / ``sources``: only these (None: all present)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    keep_t = None if templates is None else set(templates)
    keep_s = None if sources is None else set(sources)
    pooled: dict[tuple[str, str, str], Series] = {}
    for s in trials:
        block = s.get(metric) or {}
        source = source_of(s)
        if not block.get("available") or (keep_s is not None and source not in keep_s):
            continue
        for template in block.get("templates", []):
            if keep_t is not None and template not in keep_t:
                continue
            xs, ys = step_points(block, template)
            if not xs:
                continue
            key = (source, str(s["shape"]), template)
            line = pooled.setdefault(key, Series(*key))
            line.steps += xs
            line.scores += ys
            line.trajectories += 1
    return order_series(pooled.values())


def series_from_rows(rows: Iterable[Mapping]) -> list[Series]:
    """Series of step rows {source, shape, template, step, score, is_final} (one metric's rows, e.g.
    analysis.scores_table.step_rows as records): numbered steps pooled, final-only points kept apart;
    ``trajectories`` counts the distinct ``trial`` values where rows carry one."""
    pooled: dict[tuple[str, str, str], Series] = {}
    trials: dict[tuple[str, str, str], set] = {}
    for r in rows:
        key = (str(r.get("source") or DEFAULT_SOURCE), str(r["shape"]), str(r["template"]))
        line = pooled.setdefault(key, Series(*key))
        if r.get("is_final"):
            line.final_steps.append(float(r["step"]))
            line.final_scores.append(float(r["score"]))
        else:
            line.steps.append(float(r["step"]))
            line.scores.append(float(r["score"]))
        if r.get("trial") is not None:
            trials.setdefault(key, set()).add(r["trial"])
    for key, line in pooled.items():
        line.trajectories = len(trials.get(key, ())) or 1
    return order_series(pooled.values())


def pooled_points(trials: Iterable[dict], metric: str) -> dict[tuple[str, str, str], tuple[list, list, int]]:
    """{(source, shape, template): (steps, scores, trajectories)} pooling every trial's points per source."""
    return {s.key: (s.steps, s.scores, s.trajectories) for s in series_of(trials, metric)}


def pooled_fits(trials: Iterable[dict], metric: str, *, templates: Sequence[str] | None = None,
                sources: Sequence[str] | None = None, labels: dict | None = None) -> list[dict]:
    """One line per (source, shape, template) through the pooled points of that source's trials of that
    shape (Series.record; only lines that exist: 2 or more distinct steps)."""
    out = []
    for s in series_of(trials, metric, templates=templates, sources=sources):
        fit = s.fit()
        if fit is not None:
            out.append(s.record(metric, fit, labels))
    return out
