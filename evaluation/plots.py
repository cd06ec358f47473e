"""Score-vs-step scatter plots with lines of best fit, per shape and template (the paper's CLIP figure).

``draw_trajectories`` is the one drawing of that figure: the report's per-source figures
(analysis.figures) and ``plot_fits`` (`sculpt plot clip-fits`) both call it. ``plot_fits(scores,
out_dir, metric)`` draws one panel per shape, one colour per template, every given trajectory's
points pooled, and writes PNG and PDF plus a JSON of the pooled fits and the settings that made them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Iterable, Sequence

from pipeline.common.errors import InputError
from pipeline.common.io import read_json, write_json
from pipeline.trial import layout

from .fits import METRICS, LineFit, fit_line, pooled_fits, pooled_points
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


@dataclass
class Trajectory:
    """One template's points in one panel: numbered steps (fitted) and final-only points (drawn as stars)."""

    template: str
    steps: list[float]
    scores: list[float]
    final_steps: list[float] = field(default_factory=list)
    final_scores: list[float] = field(default_factory=list)


def margins(fig, nrows: int, ncols: int, *, top: float, bottom: float, left: float = 0.75, right: float = 0.2,
            hgap: float = 0.75, wgap: float = 0.65) -> None:
    """Fixed margins and gaps in inches (cheaper than tight_layout, which draws the figure once more)."""
    w, h = fig.get_size_inches()
    avail_h, avail_w = h - top - bottom, w - left - right
    hspace = hgap * nrows / max(1e-6, avail_h - (nrows - 1) * hgap)
    wspace = wgap * ncols / max(1e-6, avail_w - (ncols - 1) * wgap)
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=bottom / h,
                        hspace=hspace, wspace=wspace)


def draw_trajectories(panels: dict[str, list[Trajectory]], paths: Sequence[str | Path], *, label: str,
                      title: str, legend_title: str, ncols: int = 4) -> dict[tuple[str, str], LineFit | None]:
    """The score-vs-step figure (the paper's CLIP-fit figure), the one the report and `sculpt plot
    clip-fits` both draw: a panel per key of ``panels`` (its title), a colour per template (one legend
    below), each template's least-squares line over its numbered steps (evaluation.fits.fit_line).
    Saves the figure to every path (PNG, PDF, ...); returns {(panel, template): fit or None}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(panels)
    templates = list(dict.fromkeys(t.template for ts in panels.values() for t in ts))
    colours = plt.get_cmap("tab10")
    ncols = max(1, min(ncols, len(names)))
    nrows = int(np.ceil(len(names) / ncols))
    legend_cols = min(3, len(templates))
    legend_h = 0.28 * int(np.ceil(len(templates) / legend_cols)) + 0.25
    fig, axes = plt.subplots(nrows, ncols, figsize=(max(8.0, 4.6 * ncols), 3.6 * nrows + legend_h + 0.4),
                             squeeze=False)
    fits: dict[tuple[str, str], LineFit | None] = {}
    for idx, name in enumerate(names):
        ax = axes[idx // ncols, idx % ncols]
        for t in panels[name]:
            colour = colours(templates.index(t.template) % 10)
            ax.scatter(t.steps, t.scores, s=12, alpha=0.6, color=colour)
            if t.final_steps:
                ax.scatter(t.final_steps, t.final_scores, s=50, marker="*", color=colour, edgecolor="black",
                           linewidth=0.4)
            fit = fit_line(t.steps, t.scores)
            fits[(name, t.template)] = fit
            if fit is not None:
                xs = np.array([min(t.steps), max(t.steps)], dtype=float)
                ax.plot(xs, fit.slope * xs + fit.intercept, color=colour, linewidth=1.6)
        ax.set_title(name, fontsize=11)
        ax.set_xlabel("step")
        ax.set_ylabel(f"{label} cosine similarity")
        ax.grid(alpha=0.3)
    for idx in range(len(names), nrows * ncols):
        axes[idx // ncols, idx % ncols].axis("off")
    handles = [plt.Line2D([], [], color=colours(ti % 10), marker="o", linewidth=1.6) for ti in range(len(templates))]
    fig.legend(handles, templates, loc="lower center", ncol=legend_cols, fontsize=9, frameon=False,
               title=legend_title, title_fontsize=9)
    fig.suptitle(title, fontsize=12)
    margins(fig, nrows, ncols, top=0.6, bottom=legend_h + 0.62, left=0.85, hgap=0.85, wgap=1.0)
    for p in paths:
        p = Path(p)
        fig.savefig(p, dpi=DPI, **({"pil_kwargs": {"compress_level": 3}} if p.suffix == ".png" else {}))
    plt.close(fig)
    return fits


def plot_fits(scores: Sequence[dict], out_dir: str | Path, metric: str = "clip",
              templates: Sequence[str] | None = None, formats: Sequence[str] = ("png", "pdf"),
              stem: str | None = None) -> list[Path]:
    """Draw ``metric`` vs step for every shape (panels) and template (colours) with least-squares lines,
    every given trajectory's points pooled (draw_trajectories).

    scores: scores.json dicts; templates: which to draw (None: all present). Writes
    ``<stem>.png``, ``<stem>.pdf`` and ``<stem>.json`` (pooled fits and settings) into ``out_dir``;
    returns the written paths. An empty selection is an InputError.
    """
    if metric not in METRICS:
        raise InputError(f"metric must be one of {', '.join(METRICS)}", field="metric", value=metric)
    pooled = pooled_points(scores, metric)
    if templates is not None:
        pooled = {k: v for k, v in pooled.items() if k[1] in set(templates)}
    if not pooled:
        raise InputError(f"no {metric} scores along steps in the given trials (were they scored with weights?)",
                         field="metric", value=metric)
    panels: dict[str, list[Trajectory]] = {}
    for shape in sorted({s for s, _ in pooled}):
        n_traj = max(v[2] for (s, _), v in pooled.items() if s == shape)
        title = f"{shape} ({n_traj} trajector{'y' if n_traj == 1 else 'ies'})"
        panels[title] = [Trajectory(t, *pooled[(shape, t)][:2]) for t in sorted({t for _, t in pooled})
                         if (shape, t) in pooled]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = stem or f"{metric}_fits"
    written = [out_dir / f"{stem}.{fmt}" for fmt in formats]
    label = records_of(scores)[metric].label
    draw_trajectories(panels, written, label=label, title=f"{label} score vs step",
                      legend_title=f"prompt template (slopes and R² in {stem}.json)")
    fits = [f for f in pooled_fits(scores, metric) if templates is None or f["template"] in set(templates)]
    meta = out_dir / f"{stem}.json"
    write_json(meta, {"metric": metric, "fits": fits,
                      "config": {"metric": metric, "templates": list(templates) if templates else None,
                                 "formats": list(formats), "trials": [s["trial"] for s in scores]},
                      "made_at": datetime.now(timezone.utc).isoformat(timespec="seconds")})

    return written + [meta]
