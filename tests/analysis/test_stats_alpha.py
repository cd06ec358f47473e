"""Krippendorff's alpha through the ratings-table path, the reference beside the package, the bootstraps."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from analysis import alpha as alpha_mod
from analysis import bootstrap as boot
from analysis.ratings import load_ratings
from pipeline.cli.main import main

nan = np.nan
# Krippendorff's "C" data (4 raters x 12 units), as in the krippendorff package's docstring.
C_DATA = np.array([[1, 2, 3, 3, 2, 1, 4, 1, 2, nan, nan, nan],
                   [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, nan, 3],
                   [nan, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, nan],
                   [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, nan]])
C_EXPECTED = {"nominal": 0.743, "ordinal": 0.815, "interval": 0.849, "ratio": 0.797}


def write_long(path, matrix, question="prompt", extra_question=None):
    """Write a (R, U) matrix as a long ratings CSV (rater r<i>, item u<j>), NaN = no row."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rater_id", "item_id", "question", "rating"])
        for q, m in [(question, matrix)] + ([extra_question] if extra_question else []):
            for i, row in enumerate(m):
                for j, v in enumerate(row):
                    if np.isfinite(v):
                        w.writerow([f"r{i}", f"u{j:02d}", q, int(v)])
    return path


@pytest.mark.parametrize("level", list(C_EXPECTED))
def test_alpha_reference_values_through_the_cli(tmp_path, capsys, level):
    path = write_long(tmp_path / "ratings.csv", C_DATA)
    assert main(["stats", "alpha", str(path), "--level", level, "--bootstrap", "0"]) == 0
    out = json.loads(capsys.readouterr().out)
    res = out["results"]["prompt"]
    assert round(res["alpha"], 3) == C_EXPECTED[level]
    assert res["n_raters"] == 4 and res["n_units"] == 12
    # unit 11 has a single value (not pairable): 40 pairable values in 11 units
    assert res["n_pairable_values"] == 40 and res["n_pairable_units"] == 11
    assert out["config"]["value_domain"] == [1, 2, 3, 4, 5]


def test_reliability_matrix_round_trips_the_long_table(tmp_path):
    ratings = load_ratings(write_long(tmp_path / "r.csv", C_DATA))
    rel = alpha_mod.reliability_matrix(ratings, "prompt")
    np.testing.assert_array_equal(np.isnan(rel.matrix), np.isnan(C_DATA))
    np.testing.assert_array_equal(np.nan_to_num(rel.matrix), np.nan_to_num(C_DATA))


@pytest.mark.parametrize("level", alpha_mod.LEVELS)
def test_reference_coincidences_match_the_package(level):
    rng = np.random.default_rng(3)
    for _ in range(5):
        m = rng.integers(1, 6, size=(6, 30)).astype(float)
        m[rng.random(m.shape) < 0.3] = nan
        ref = alpha_mod.alpha_parts(m, level).alpha
        assert ref == pytest.approx(alpha_mod.krippendorff_alpha(m, level), abs=1e-12)


def test_value_domain_is_explicit():
    # only values 1 and 2 occur; alpha is computed over the domain 1..5 as passed to the package
    m = np.array([[1, 1, 2, 2, 1], [1, 2, 2, 2, 1]], dtype=float)
    a = alpha_mod.krippendorff_alpha(m, "ordinal")
    import krippendorff

    assert a == pytest.approx(krippendorff.alpha(reliability_data=m, level_of_measurement="ordinal",
                                                 value_domain=[1, 2, 3, 4, 5]))


def test_alpha_is_undefined_without_variation():
    m = np.full((3, 4), 3.0)
    assert np.isnan(alpha_mod.krippendorff_alpha(m, "ordinal"))
    assert boot.hayes_krippendorff(m, "ordinal", resamples=10).low is None


def _agreeing_matrix(n_units: int, seed: int, n_raters: int = 4, noise: float = 0.8) -> np.ndarray:
    rng = np.random.default_rng(seed)
    truth = rng.integers(1, 6, size=n_units)
    m = np.clip(np.rint(truth + rng.normal(0, noise, size=(n_raters, n_units))), 1, 5)
    m[rng.random(m.shape) < 0.1] = nan
    return m


@pytest.mark.parametrize("method", boot.METHODS)
def test_bootstrap_covers_the_estimate_and_narrows_with_units(method):
    widths = []
    for n_units in (8, 60):
        m = _agreeing_matrix(n_units, seed=n_units)
        a = alpha_mod.krippendorff_alpha(m, "ordinal")
        kw = {"n_raters": 4} if method == "hayes-krippendorff" else {}
        r = boot.bootstrap(m, "ordinal", method=method, resamples=2000, seed=1, **kw)
        assert r.low <= a <= r.high
        assert -1 <= r.low <= r.high <= 1
        widths.append(r.high - r.low)
    assert widths[1] < 0.7 * widths[0]


def test_hayes_krippendorff_draws_and_centre():
    r = boot.hayes_krippendorff(C_DATA, "interval", resamples=4000, seed=7)
    # M = min(25 Q, n.. (m - 1) / 2) = min(25 Q, 40 * 3 / 2) = 60
    assert r.draws_per_resample == 60
    # alpha* = 1 - mean(delta^2 of drawn pairs) / D_e is unbiased for 1 - D_o / D_e
    assert r.mean == pytest.approx(0.849, abs=0.01)
    assert sum(1 for v in r.q_below.values() if not 0 <= v <= 1) == 0
    assert r.q_below["0.5"] <= r.q_below["0.8"] <= r.q_below["0.9"]


def test_bootstrap_is_deterministic_per_seed():
    a = boot.hayes_krippendorff(C_DATA, "ordinal", resamples=500, seed=3)
    b = boot.hayes_krippendorff(C_DATA, "ordinal", resamples=500, seed=3)
    c = boot.hayes_krippendorff(C_DATA, "ordinal", resamples=500, seed=4)
    assert (a.low, a.high) == (b.low, b.high)
    assert (a.low, a.high, a.mean) != (c.low, c.high, c.mean)


def test_alpha_cli_bootstrap_and_question_filter(tmp_path, capsys):
    other = _agreeing_matrix(12, seed=2)[:, :12]
    path = write_long(tmp_path / "r.csv", C_DATA, extra_question=("quality", other))
    assert main(["stats", "alpha", str(path), "--bootstrap", "300", "--seed", "5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["results"]) == {"prompt", "quality"}
    b = out["results"]["prompt"]["bootstrap"]
    assert b["method"] == "hayes-krippendorff" and b["resamples"] == 300 and b["seed"] == 5
    assert b["low"] <= out["results"]["prompt"]["alpha"] <= b["high"]
    assert main(["stats", "alpha", str(path), "--question", "quality", "--method", "units", "--bootstrap", "200"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out["results"]) == ["quality"]
    assert out["results"]["quality"]["bootstrap"]["method"] == "units"


def test_hayes_krippendorff_indeterminate_resamples_are_zero():
    # 2 raters, 3 units: (3,3), (3,3), (3,4): o_33 = 4, o_34 = o_43 = 1, n.. = 6, Q = 3, M = min(75, 6*1/2) = 3
    m = np.array([[3, 3, 3], [3, 3, 4]], dtype=float)
    r = boot.hayes_krippendorff(m, "interval", resamples=20000, seed=2)
    assert r.draws_per_resample == 3
    # all 3 draws from cell (3,3), probability (4/6)^3: no variation, alpha set to 0 (step 4)
    assert r.undefined_resamples / 20000 == pytest.approx((2 / 3) ** 3, abs=0.015)
    parts = alpha_mod.alpha_parts(m, "interval")
    # otherwise k of the 3 draws hit (3,4): alpha* = 1 - k * 1 / (3 D_e), floored at -1
    possible = {0.0} | {max(-1.0, 1 - k / (3 * parts.d_e)) for k in (1, 2, 3)}
    assert any(abs(r.low - v) < 1e-12 for v in possible) and any(abs(r.high - v) < 1e-12 for v in possible)


def test_kalpha_order_statistics():
    alphas = np.arange(1, 1001) / 1000.0  # sorted alpha* = 0.001 .. 1.000
    lo, hi = boot._kalpha_limits(alphas, 0.95)
    assert (lo, hi) == (0.025, 0.976)  # the 25th and the 976th of 1000, as KALPHA reports them
