"""Score-vs-step fits from scores.json trajectories, against scipy.stats.linregress."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from analysis.fits import compute_fits, least_squares
from analysis.scores_table import step_rows
from report_inputs import TEMPLATES, scores_json


def test_least_squares_matches_linregress(rng):
    x = np.arange(20, dtype=float)
    y = 0.3 + 0.002 * x + rng.normal(0, 0.003, 20)
    slope, intercept, r2 = least_squares(x, y)
    ref = stats.linregress(x, y)
    assert slope == pytest.approx(ref.slope) and intercept == pytest.approx(ref.intercept)
    assert r2 == pytest.approx(ref.rvalue ** 2)
    assert least_squares([1.0], [2.0]) == (None, None, None)
    assert least_squares([1.0, 2.0], [3.0, 3.0])[2] is None  # constant score: R^2 undefined


def test_fits_pool_trials_and_leave_out_final():
    scores = [scores_json(f"t{k}", "X", "oracle", k, 0.3, 3, n_steps=5) for k in range(3)]
    scores[0]["clip"]["steps"][-1]["scores"] = {t: 9.0 for t in TEMPLATES}  # 'final' would wreck the fit
    rows = step_rows(scores)
    assert not rows["is_final"].any() and len(rows) == 3 * 5 * len(TEMPLATES) * 2
    fits = {(f.metric, f.template): f for f in compute_fits(rows)}
    f = fits[("clip", TEMPLATES[0])]
    d = rows[(rows.metric == "clip") & (rows.template == TEMPLATES[0])]
    ref = stats.linregress(d["step"], d["score"])
    assert f.n == 15 and f.slope == pytest.approx(ref.slope) and f.r2 == pytest.approx(ref.rvalue ** 2)
    assert f.slope == pytest.approx(0.002, abs=5e-4)


def test_final_only_and_unavailable_metrics():
    s = scores_json("t", "X", "pipeline", 0, 0.3, 3)
    s["clip"]["steps"] = [{"step": "final", "scores": {TEMPLATES[0]: 0.31}}]
    s["pointclip"] = {"available": False, "reason": "no weights", "steps": []}
    rows = step_rows([s])
    assert len(rows) == 1 and rows.iloc[0]["is_final"] and rows.iloc[0]["step"] == 0
    assert compute_fits(rows) == []


def test_fits_keep_sources_apart_and_the_report_figure_has_a_line_per_source(tmp_path):
    from analysis.figures import trajectory_fits

    scores = [scores_json(f"p{k}", "X", "pipeline", k, 0.3, 3, n_steps=5, slope=0.004) for k in range(2)]
    scores += [scores_json(f"o{k}", "X", "oracle", 10 + k, 0.3, 3, n_steps=5, slope=-0.002) for k in range(2)]
    rows = step_rows(scores)
    fits = {(f.metric, f.source, f.template): f for f in compute_fits(rows)}
    assert fits[("clip", "pipeline", TEMPLATES[0])].slope == pytest.approx(0.004, abs=5e-4)
    assert fits[("clip", "oracle", TEMPLATES[0])].slope == pytest.approx(-0.002, abs=5e-4)
    drawn = trajectory_fits(rows, tmp_path / "fits.png", metric="clip")
    assert (tmp_path / "fits.png").is_file()
    assert {(r["source"], r["template"]) for r in drawn} == {(s, t) for s in ("pipeline", "oracle") for t in TEMPLATES}
    by = {(r["source"], r["template"]): r for r in drawn}
    assert by[("pipeline", TEMPLATES[0])]["slope"] == pytest.approx(fits[("clip", "pipeline", TEMPLATES[0])].slope)
