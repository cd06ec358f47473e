"""Score-vs-step scatter plots with lines of best fit (the paper's CLIP figure), per shape and source.

``draw_trajectories`` is the one drawing of that figure. Given trajectories that name their source
it draws a line and a colour per source (a marker and dash per template where there are several),
with each line's slope and R² in its panel's legend; trajectories without a source get a colour per
template (the report's per-source figures, analysis.figures). ``draw_series`` draws
evaluation.fits.Series (one per source, shape and template) that way, and ``plot_fits`` (`sculpt plot
clip-fits`) draws every given trial's points, pooled per source, shape and template, and writes PNG
and PDF plus a JSON and a CSV of the fits (one record per line, its source named) and the settings.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Sequence

from pipeline.common.errors import InputError
from pipeline.common.io import read_json, write_json
from pipeline.trial import layout
from pipeline.trial.ratings import SOURCE_LABELS, source_label, source_order

from .fits import METRICS, LineFit, Series, fit_line, series_of
from .metrics import records_of


def load_scores(paths: Iterable[str | Path]) -> list[dict]:
    """scores.json dicts of trial directories (or of scores.json files given directly)."""
    out = []
    for p in paths:
        p = Path(p)
        f = p / layout.SCORES_JSON if p.is_dir() else p
        if not f.is_file():
            raise InputError("has no scores.json; run `sculpt score` on it first", file=str(p))
        data = read_json(f)
        for key in ("shape", "trial"):
            if key not in data:
                raise InputError("is not a scores.json (no '%s')" % key, file=str(f))
        out.append(data)
    if not out:
        raise InputError("no trials given")
    return out


DPI = 150
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "h")  # one per template where colours are sources
DASHES = ("-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)), (0, (1, 1)), (0, (8, 2)))
FIT_FIELDS = ("metric", "source", "source_label", "shape", "template", "trajectories", "slope", "intercept",
              "r2", "n")


@dataclass
class Trajectory:
    """One template's points in one panel: numbered steps (fitted) and final-only points (drawn as stars);
    ``source`` (a trial source) makes the colour that source's (draw_trajectories)."""

    template: str
    steps: list[float]
    scores: list[float]
    final_steps: list[float] = field(default_factory=list)
    final_scores: list[float] = field(default_factory=list)
    source: str | None = None
    trajectories: int | None = None  # how many trials gave the points (named in the line's legend entry)


def margins(fig, nrows: int, ncols: int, *, top: float, bottom: float, left: float = 0.75, right: float = 0.2,
            hgap: float = 0.75, wgap: float = 0.65) -> None:
    """Fixed margins and gaps in inches (cheaper than tight_layout, which draws the figure once more)."""
    w, h = fig.get_size_inches()
    avail_h, avail_w = h - top - bottom, w - left - right
    hspace = hgap * nrows / max(1e-6, avail_h - (nrows - 1) * hgap)
    wspace = wgap * ncols / max(1e-6, avail_w - (ncols - 1) * wgap)
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        hspace=hspace, wspace=wspace)


def source_colour_index(source: str, sources: Sequence[str]) -> int:
    """tab10 index of a source: pipeline, oracle, human always 0, 1, 2 (the same colour in every figure),
    other sources the next ones in ``sources``' order."""
    known = list(SOURCE_LABELS)
    if source in known:
        return known.index(source)
    others = [s for s in sources if s not in known]
    return len(known) + others.index(source)


def _line_label(fit: LineFit | None, name: str) -> str:
    if fit is None:
        return f"{name}: no line"
    r2 = "undefined" if fit.r2 is None else f"{fit.r2:.2f}"
    return f"{name}: slope {fit.slope:+.2g}/step, R² {r2}"


def draw_trajectories(panels: dict[str, list[Trajectory]], paths: Sequence[str | Path], *, label: str,
                      title: str, legend_title: str, ncols: int = 4, labels: dict | None = None) -> dict:
    """The score-vs-step figure (the paper's CLIP-fit figure), the one the report and `sculpt plot
    clip-fits` both draw: a panel per key of ``panels`` (its title), each trajectory's least-squares
    line over its numbered steps (evaluation.fits.fit_line), one legend below.

    Trajectories with a ``source``: a colour per source (its label from pipeline.trial.ratings, or
    ``labels``), a marker and dash per template where there are several, and in each panel a legend
    of its lines' slope and R²; returns {(panel, source, template): fit or None}. Trajectories without
    one: a colour per template; returns {(panel, template): fit or None}. Saves the figure to every
    path (PNG, PDF, ...)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(panels)
    every = [t for ts in panels.values() for t in ts]
    by_source = any(t.source is not None for t in every)
    templates = list(dict.fromkeys(t.template for t in every))
    sources = source_order(t.source for t in every if t.source is not None) if by_source else []
    colours = plt.get_cmap("tab10")

    def colour(t: Trajectory):
        if by_source:
            return colours(source_colour_index(t.source or "", sources) % 10)
        return colours(templates.index(t.template) % 10)

    def style(t: Trajectory) -> tuple[str, object]:
        if not by_source or len(templates) == 1:
            return "o", "-"
        i = templates.index(t.template)
        return MARKERS[i % len(MARKERS)], DASHES[i % len(DASHES)]

    if by_source:
        entries = [(s, None) for s in sources] + ([(None, t) for t in templates] if len(templates) > 1 else [])
    else:
        entries = [(None, t) for t in templates]
    legend_cols = max(1, min(3, len(entries)))
    legend_h = 0.28 * int(np.ceil(len(entries) / legend_cols)) + 0.25
    ncols = max(1, min(ncols, len(names)))
    nrows = int(np.ceil(len(names) / ncols))
    # with sources, each panel's legend (a line per source and template) sits below its axes
    panel_legend_h = (0.17 * max(len(ts) for ts in panels.values()) + 0.2) if by_source else 0.0
    panel_h = 3.6 + panel_legend_h
    panel_w = 5.6 if by_source and len(templates) > 1 else 4.6  # room for the template in each entry
    fig, axes = plt.subplots(nrows, ncols, figsize=(max(8.0, panel_w * ncols), panel_h * nrows + legend_h + 0.4),
                             squeeze=False)
    fits: dict = {}
    for idx, name in enumerate(names):
        ax = axes[idx // ncols, idx % ncols]
        for t in panels[name]:
            c = colour(t)
            marker, dash = style(t)
            ax.scatter(t.steps, t.scores, s=12, alpha=0.6, color=c, marker=marker)
            if t.final_steps:
                ax.scatter(t.final_steps, t.final_scores, s=50, marker="*", color=c, edgecolor="black",
                           linewidth=0.4)
            fit = fit_line(t.steps, t.scores)
            if by_source:
                fits[(name, t.source, t.template)] = fit
                who = source_label(t.source, labels) + (f" · {t.template}" if len(templates) > 1 else "")
                if t.trajectories:
                    who += f", {t.trajectories} trial{'' if t.trajectories == 1 else 's'}"
                line_label = _line_label(fit, who)
            else:
                fits[(name, t.template)] = fit
                line_label = None
            if fit is not None:
                xs = np.array([min(t.steps), max(t.steps)], dtype=float)
                ax.plot(xs, fit.slope * xs + fit.intercept, color=c, linewidth=1.6, linestyle=dash,
                        label=line_label)
            elif line_label is not None:  # no line (one step): still named, with its points' style
                ax.plot([], [], color=c, marker=marker, linestyle="none", label=line_label)
        ax.set_title(name, fontsize=11)
        ax.set_xlabel("step")
        ax.set_ylabel(f"{label} cosine similarity")
        ax.grid(alpha=0.3)
        if by_source and panels[name]:
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), frameon=False,
                      borderaxespad=0.0, handlelength=2.6)
    for idx in range(len(names), nrows * ncols):
        axes[idx // ncols, idx % ncols].axis("off")
    handles, texts = [], []
    for source, template in entries:
        if source is not None:
            handles.append(plt.Line2D([], [], color=colours(source_colour_index(source, sources) % 10),
                                      marker="o", linewidth=1.6))
            texts.append(source_label(source, labels))
        elif by_source:
            i = templates.index(template)
            handles.append(plt.Line2D([], [], color="0.35", marker=MARKERS[i % len(MARKERS)],
                                      linestyle=DASHES[i % len(DASHES)], linewidth=1.4))
            texts.append(template)
        else:
            handles.append(plt.Line2D([], [], color=colours(templates.index(template) % 10), marker="o",
                                      linewidth=1.6))
            texts.append(template)
    fig.legend(handles, texts, loc="lower center", ncol=legend_cols, fontsize=9, frameon=False,
               title=legend_title, title_fontsize=9)
    fig.suptitle(title, fontsize=12)
    margins(fig, nrows, ncols, top=0.6, bottom=legend_h + 0.62 + panel_legend_h, left=0.85,
            hgap=0.85 + panel_legend_h, wgap=1.0)
    for p in paths:
        p = Path(p)
        fig.savefig(p, dpi=DPI, **({"pil_kwargs": {"compress_level": 3}} if p.suffix == ".png" else {}))
    plt.close(fig)
    return fits


def panel_title(shape: str, series: Sequence[Series]) -> str:
    """'flower (5 trajectories)': the shape and how many trials gave its points (each source's count is
    in its line's legend entry)."""
    per: dict[str, int] = {}
    for s in series:
        per[s.source] = max(per.get(s.source, 0), s.trajectories)
    total = sum(per.values())
    return f"{shape} ({total} trajector{'y' if total == 1 else 'ies'})"


def draw_series(series: Sequence[Series], paths: Sequence[str | Path], *, metric: str, label: str, title: str,
                legend_title: str = "source (slope and R² of each line in its panel)", ncols: int = 4,
                labels: dict | None = None) -> list[dict]:
    """Draw evaluation.fits.Series (a panel per shape, a line and colour per source) with
    draw_trajectories; returns one record per line (Series.record, the fit as drawn)."""
    by_shape: dict[str, list[Series]] = {}
    for s in series:
        by_shape.setdefault(s.shape, []).append(s)
    panels = {panel_title(shape, ss): [Trajectory(s.template, s.steps, s.scores, s.final_steps,
                                                          s.final_scores, source=s.source,
                                                          trajectories=s.trajectories) for s in ss]
              for shape, ss in by_shape.items()}
    titles = dict(zip(by_shape, panels))
    drawn = draw_trajectories(panels, paths, label=label, title=title, legend_title=legend_title, ncols=ncols,
                              labels=labels)
    return [s.record(metric, drawn[(titles[s.shape], s.source, s.template)], labels) for s in series]


def plot_fits(scores: Sequence[dict], out_dir: str | Path, metric: str = "clip",
              templates: Sequence[str] | None = None, formats: Sequence[str] = ("png", "pdf"),
              stem: str | None = None, sources: Sequence[str] | None = None) -> list[Path]:
    """Draw ``metric`` vs step for every shape (panels) with a least-squares line and a colour per source
    (draw_series), every given trajectory's points pooled per source, shape and template.

    scores: scores.json dicts; templates / sources: which to draw (None: all present). Writes
    ``<stem>.png``, ``<stem>.pdf``, ``<stem>.json`` (the fits, one per line with its source, and the
    settings) and ``<stem>.csv`` (the fits) into ``out_dir``; returns the written paths. An empty
    selection is an InputError.
    """
    if metric not in METRICS:
        raise InputError(f"metric must be one of {', '.join(METRICS)}", field="metric", value=metric)
    series = series_of(scores, metric, templates=templates, sources=sources)
    if not series:
        what = f" of source {', '.join(sources)}" if sources else ""
        raise InputError(f"no {metric} scores along steps in the given trials{what} (were they scored with "
                         "weights?)", field="metric", value=metric)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or f"{metric}_fits"
    written = [out_dir / f"{stem}.{fmt}" for fmt in formats]
    name = records_of(scores)[metric].label
    present = source_order(s.source for s in series)
    fits = draw_series(series, written, metric=metric, label=name,
                       title=f"{name} score vs step, a line per source",
                       legend_title=f"source (slope and R² of each line in its panel and in {stem}.json)")
    meta = out_dir / f"{stem}.json"
    write_json(meta, {"metric": metric, "sources": {s: source_label(s) for s in present}, "fits": fits,
                      "config": {"metric": metric, "templates": list(templates) if templates else None,
                                 "sources": list(sources) if sources else None, "formats": list(formats),
                                 "trials": [s["trial"] for s in scores]},
                      "made_at": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    table = out_dir / f"{stem}.csv"
    with open(table, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIT_FIELDS)
        w.writeheader()
        for rec in fits:
            w.writerow({k: rec.get(k) for k in FIT_FIELDS})
    return written + [meta, table]
