"""Score-vs-step least-squares lines (paper, 'Analysis of CLIP Scores'): per trajectory and template,
and per shape and template with the points of many trajectories pooled, as the paper's figure.

Only numbered steps enter a fit (the 'final' entry repeats the last state's image and is left out).
R^2 is the squared Pearson correlation, as scipy.stats.linregress reports it; for a constant score it
is undefined (0 / 0) and is None. This is the one fit of the project: analysis.fits uses it too.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

from .metrics import METRICS as _RECORDS

METRICS = _RECORDS.trajectory_names()  # the metrics scored at every step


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
    """scores.json's 'fits': one line per metric and template over the trial's steps."""
    out = []
    for metric in METRICS:
        block = scores.get(metric) or {}
        if not block.get("available"):
            continue
        for template in block.get("templates", []):
            fit = fit_line(*step_points(block, template))
            if fit is not None:
                out.append({"metric": metric, "template": template, **asdict(fit)})
    return out


def pooled_points(trials: Iterable[dict], metric: str) -> dict[tuple[str, str], tuple[list[int], list[float], int]]:
    """{(shape, template): (steps, scores, trajectories)} pooling every trial's points."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    pooled: dict[tuple[str, str], tuple[list[int], list[float], int]] = {}
    for s in trials:
        block = s.get(metric) or {}
        if not block.get("available"):
            continue
        for template in block.get("templates", []):
            xs, ys = step_points(block, template)
            if not xs:
                continue
            px, py, k = pooled.get((s["shape"], template), ([], [], 0))
            pooled[(s["shape"], template)] = (px + xs, py + ys, k + 1)
    return pooled


def pooled_fits(trials: Iterable[dict], metric: str) -> list[dict]:
    """One line per (shape, template) through the pooled points of all trajectories of that shape."""
    out = []
    for (shape, template), (xs, ys, k) in sorted(pooled_points(trials, metric).items()):
        fit = fit_line(xs, ys)
        if fit is not None:
            out.append({"metric": metric, "shape": shape, "template": template, "trajectories": k, **asdict(fit)})
    return out
