"""Score-vs-step least-squares fits agree with scipy.stats.linregress; pooled fits and the plot."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from evaluation.fits import fit_line, pooled_fits, pooled_points, trial_fits
from pipeline.common.errors import InputError


@pytest.mark.parametrize("seed", range(6))
def test_trajectory_fit_agrees_with_linregress(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 40))
    x = np.sort(rng.integers(0, 30, size=n)).astype(float)
    x[0], x[-1] = 0, 31  # not constant
    y = 0.21 + rng.normal(0, 0.01) * x + rng.normal(0, 0.02, size=n)
    ours = fit_line(x, y)
    ref = stats.linregress(x, y)
    assert ours.n == n
    assert ours.slope == pytest.approx(ref.slope, abs=1e-12, rel=1e-9)
    assert ours.intercept == pytest.approx(ref.intercept, abs=1e-12, rel=1e-9)
    assert ours.r2 == pytest.approx(ref.rvalue ** 2, abs=1e-12)


def test_trajectory_fit_edge_cases():
    assert fit_line([1.0], [2.0]) is None
    assert fit_line([2, 2, 2], [1, 2, 3]) is None  # constant step: no line
    flat = fit_line([0, 1, 2, 3], [0.3, 0.3, 0.3, 0.3])
    assert flat.slope == 0 and flat.intercept == pytest.approx(0.3) and flat.r2 is None  # undefined, 0 / 0
    exact = fit_line([0, 1, 2], [1, 3, 5])
    assert (exact.slope, exact.intercept, exact.r2) == pytest.approx((2, 1, 1))
    with pytest.raises(ValueError):
        fit_line([0, 1], [1, 2, 3])


def _scores(shape, trial, clip_steps, pc_steps=None, available=True, source="pipeline"):
    def block(points, templates):
        steps = [{"step": i, "scores": {t: v + 0.01 * k for k, t in enumerate(templates)}} for i, v in points]
        return {"available": available, "templates": list(templates), "steps": steps}

    clip = block(clip_steps, ["a {shape} shape in clay", "{shape}"])
    clip["steps"].append({"step": "final", "scores": {"a {shape} shape in clay": 9.0, "{shape}": 9.0}})
    pc = block(pc_steps or [], ["{shape}"]) if pc_steps else {"available": False, "templates": [], "steps": []}
    return {"trial": trial, "shape": shape, "source": source, "clip": clip, "pointclip": pc}


def test_trajectory_fits_per_trial_skip_final_and_unavailable():
    s = _scores("x", "t0", [(0, 0.20), (1, 0.22), (2, 0.21), (3, 0.25)], [(0, 0.1), (1, 0.2)])
    fits = {(f["metric"], f["template"]): f for f in trial_fits(s)}
    assert {f["source"] for f in fits.values()} == {"pipeline"}
    assert set(fits) == {("clip", "a {shape} shape in clay"), ("clip", "{shape}"), ("pointclip", "{shape}")}
    ref = stats.linregress([0, 1, 2, 3], [0.20, 0.22, 0.21, 0.25])
    f = fits[("clip", "a {shape} shape in clay")]
    assert f["n"] == 4 and f["slope"] == pytest.approx(ref.slope) and f["r2"] == pytest.approx(ref.rvalue ** 2)
    assert trial_fits(_scores("x", "t1", [(0, 0.2), (1, 0.3)], available=False)) == []


def test_trajectory_fits_pooled_across_trajectories_per_shape():
    trials = [_scores("flower", "f0", [(0, 0.20), (1, 0.24), (2, 0.26)]),
              _scores("flower", "f1", [(0, 0.19), (1, 0.20), (2, 0.25), (3, 0.27)]),
              _scores("x", "x0", [(0, 0.30), (1, 0.28)])]
    pooled = pooled_points(trials, "clip")
    xs, ys, k = pooled[("pipeline", "flower", "{shape}")]
    assert k == 2 and xs == [0, 1, 2, 0, 1, 2, 3]
    fits = {(f["shape"], f["template"]): f for f in pooled_fits(trials, "clip")}
    assert {f["source"] for f in fits.values()} == {"pipeline"}
    ref = stats.linregress(xs, ys)
    f = fits[("flower", "{shape}")]
    assert f["trajectories"] == 2 and f["n"] == 7
    assert f["slope"] == pytest.approx(ref.slope) and f["r2"] == pytest.approx(ref.rvalue ** 2)
    assert fits[("x", "{shape}")]["slope"] == pytest.approx(-0.02)
    with pytest.raises(ValueError):
        pooled_points(trials, "nope")


def test_trajectory_fit_plot_writes_png_pdf_and_fits(tmp_path):
    from evaluation.plots import load_scores, plot_fits
    from pipeline.common.io import read_json, write_json

    trials = [_scores("flower", "f0", [(0, 0.20), (1, 0.24), (2, 0.26)]),
              _scores("pottery", "p0", [(0, 0.19), (1, 0.20), (2, 0.25)])]
    for s in trials:
        write_json(tmp_path / s["trial"] / "scores.json", s)
    loaded = load_scores([tmp_path / "f0", tmp_path / "p0" / "scores.json"])
    paths = plot_fits(loaded, tmp_path / "plots", metric="clip")
    names = sorted(p.name for p in paths)
    assert names == ["clip_fits.csv", "clip_fits.json", "clip_fits.pdf", "clip_fits.png"]
    assert (tmp_path / "plots" / "clip_fits.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "plots" / "clip_fits.pdf").read_bytes()[:4] == b"%PDF"
    meta = read_json(tmp_path / "plots" / "clip_fits.json")
    assert {(f["shape"], f["template"]) for f in meta["fits"]} == {
        ("flower", "a {shape} shape in clay"), ("flower", "{shape}"),
        ("pottery", "a {shape} shape in clay"), ("pottery", "{shape}")}
    assert meta["config"]["trials"] == ["f0", "p0"]
    with pytest.raises(InputError, match="no pointclip scores"):
        plot_fits(loaded, tmp_path / "plots", metric="pointclip")
    with pytest.raises(InputError, match="run `sculpt score`"):
        load_scores([tmp_path / "missing"])


def test_trajectory_fit_plot_cli(tmp_path, capsys):
    from pipeline.cli.main import main
    from pipeline.common.io import write_json

    s = _scores("x", "x0", [(0, 0.30), (1, 0.28), (2, 0.33)], [(0, 0.1), (1, 0.2), (2, 0.25)])
    write_json(tmp_path / "x0" / "scores.json", s)
    assert main(["plot", "clip-fits", str(tmp_path / "x0"), "--out", str(tmp_path / "out"),
                 "--metric", "pointclip"]) == 0
    assert (tmp_path / "out" / "pointclip_fits.png").is_file() and (tmp_path / "out" / "pointclip_fits.pdf").is_file()
    assert main(["plot", "clip-fits", str(tmp_path / "none"), "--out", str(tmp_path / "out")]) == 2


# --- a line per source -------------------------------------------------------------------------------

def _linear(slope, intercept, steps, noise, rng):
    return [(int(x), float(intercept + slope * x + rng.normal(0, noise))) for x in steps]


def test_trajectory_fits_never_pool_two_sources():
    """The issue: pipeline and oracle trials of one shape were pooled into one line."""
    rng = np.random.default_rng(0)
    trials = [_scores("flower", f"p{i}", _linear(0.010, 0.20, range(6), 0.002, rng)) for i in range(2)]
    trials += [_scores("flower", f"o{i}", _linear(-0.004, 0.30, range(6), 0.002, rng), source="oracle")
               for i in range(3)]
    fits = {(f["source"], f["template"]): f for f in pooled_fits(trials, "clip")}
    assert set(fits) == {(s, t) for s in ("pipeline", "oracle") for t in ("a {shape} shape in clay", "{shape}")}
    for source, slope, k in (("pipeline", 0.010, 2), ("oracle", -0.004, 3)):
        f = fits[(source, "{shape}")]
        xs, ys, _ = pooled_points(trials, "clip")[(source, "flower", "{shape}")]
        ref = stats.linregress(xs, ys)
        assert f["trajectories"] == k and f["n"] == 6 * k
        assert f["slope"] == pytest.approx(ref.slope) and f["r2"] == pytest.approx(ref.rvalue ** 2)
        assert f["slope"] == pytest.approx(slope, abs=0.001)
    assert fits[("oracle", "{shape}")]["source_label"] == "Oracle (simulated)"


def test_trajectory_fit_plot_cli_draws_a_line_per_source(tmp_path, capsys):
    """`sculpt plot clip-fits` on pipeline and oracle trials of known, different slopes: the figure's
    fits (JSON and CSV beside the PNG) hold one line per source with its slope, R² and label."""
    import csv

    from pipeline.cli.main import main
    from pipeline.common.io import read_json, write_json
    from pipeline.trial.ratings import SOURCE_LABELS

    rng = np.random.default_rng(1)
    slopes = {"pipeline": 0.012, "oracle": -0.006}
    dirs = []
    for source, slope in slopes.items():
        for i in range(3):
            s = _scores("chair", f"{source}{i}", _linear(slope, 0.25, range(8), 0.001, rng), source=source)
            write_json(tmp_path / s["trial"] / "scores.json", s)
            dirs.append(str(tmp_path / s["trial"]))
    assert main(["plot", "clip-fits", *dirs, "--out", str(tmp_path / "out"), "--template", "{shape}"]) == 0
    out = tmp_path / "out"
    assert (out / "clip_fits.png").read_bytes()[:4] == b"\x89PNG"
    meta = read_json(out / "clip_fits.json")
    fits = {f["source"]: f for f in meta["fits"]}
    assert set(fits) == set(slopes) and len(meta["fits"]) == 2
    for source, slope in slopes.items():
        f = fits[source]
        assert f["slope"] == pytest.approx(slope, abs=5e-4) and f["r2"] > 0.9
        assert f["source_label"] == SOURCE_LABELS[source] and f["trajectories"] == 3 and f["n"] == 24
        assert f["shape"] == "chair" and f["template"] == "{shape}"
    assert meta["sources"] == {"pipeline": "Full pipeline", "oracle": "Oracle (simulated)"}
    with open(out / "clip_fits.csv") as fh:
        rows = {r["source"]: r for r in csv.DictReader(fh)}
    assert {s: float(r["slope"]) for s, r in rows.items()} == pytest.approx({s: fits[s]["slope"] for s in slopes})
    # one source alone: only its line
    assert main(["plot", "clip-fits", *dirs, "--out", str(tmp_path / "o2"), "--source", "oracle"]) == 0
    assert {f["source"] for f in read_json(tmp_path / "o2" / "clip_fits.json")["fits"]} == {"oracle"}
    assert main(["plot", "clip-fits", *dirs, "--out", str(tmp_path / "o3"), "--source", "human"]) == 2


def test_trajectory_plot_draws_a_line_and_colour_per_source(tmp_path, monkeypatch):
    """The figure itself: in each panel, one line per source, in that source's colour, its legend entry
    the source's label with slope and R²; a source keeps its colour whatever else is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    from evaluation.fits import series_of
    from evaluation.plots import draw_series

    rng = np.random.default_rng(2)
    trials = [_scores("X", "p0", _linear(0.01, 0.2, range(5), 0.001, rng)),
              _scores("X", "h0", _linear(-0.01, 0.3, range(5), 0.001, rng), source="human")]
    seen = {}
    real_close = plt.close

    def keep(fig=None):  # look at the figure before it is closed
        if fig is not None and hasattr(fig, "axes"):
            seen["fig"] = fig
        return real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    recs = draw_series(series_of(trials, "clip", templates=["{shape}"]), [tmp_path / "f.png"], metric="clip",
                       label="CLIP", title="t")
    ax = seen["fig"].axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 2]
    colours = {to_hex(ln.get_color()) for ln in lines}
    tab10 = plt.get_cmap("tab10")
    assert len(lines) == 2 and colours == {to_hex(tab10(0)), to_hex(tab10(2))}  # pipeline C0, human C2
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len(texts) == 2 and texts[0].startswith("Full pipeline, 1 trial: slope +") and "R² " in texts[0]
    assert texts[1].startswith("Human oracle, 1 trial: slope -")
    assert [r["source"] for r in recs] == ["pipeline", "human"] and recs[1]["slope"] < 0 < recs[0]["slope"]
