"""Report figures as PNG files (matplotlib, Agg backend, no display needed).

- ``ratings_bars``: mean human rating per shape and source, one panel per question, error bars
  +- population std (as Table 2).
- ``trajectory_fits``: the paper's CLIP-fit figure: score vs step, a panel per shape, a line and a
  colour per source (a marker per prompt template), each its least-squares line over the numbered
  steps (the ``final`` entry repeats the last state and is not drawn; a trajectory with only
  ``final`` is a star); the same drawing as `sculpt plot clip-fits` (evaluation.plots.draw_series).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evaluation.metrics import METRICS
from evaluation.plots import DPI, margins
from pipeline.trial.ratings import QUESTION_TITLES, QUESTIONS, SCALE

from .fits import series

METRIC_NAMES = {m.name: m.label for m in METRICS}  # evaluation.metrics' labels


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 3})
    plt.close(fig)


def scale_error_bars(means, stds, low: float = SCALE[0], high: float = SCALE[-1]) -> list[np.ndarray]:
    """[below, above] error-bar lengths of mean +- std, cut so that no bar runs past the rating scale."""
    m, sd = np.asarray(means, float), np.asarray(stds, float)
    return [np.clip(np.minimum(sd, m - low), 0, None), np.clip(np.minimum(sd, high - m), 0, None)]


def ratings_bars(ratings, path: str | Path, sources: list[str], title: str | None = None) -> Path:
    """Grouped bars of the mean rating per shape (x) and source (bars), one panel per question."""
    plt = _plt()
    shapes = list(dict.fromkeys(ratings["shape"].astype(str)))
    questions = [q for q in QUESTIONS if (ratings["question"] == q).any()]
    fig, axes = plt.subplots(len(questions), 1, figsize=(max(6.0, 1.1 * len(shapes) + 2), 3.6 * len(questions)),
                             squeeze=False)
    width = 0.8 / max(1, len(sources))
    x = np.arange(len(shapes))
    for ax, q in zip(axes[:, 0], questions):
        sub = ratings[ratings["question"] == q]
        for i, source in enumerate(sources):
            means, stds = [], []
            for shape in shapes:
                v = sub.loc[(sub["shape"].astype(str) == shape) & (sub["source"].astype(str) == source), "rating"]
                v = np.asarray(v, dtype=float)
                means.append(v.mean() if len(v) else np.nan)
                stds.append(v.std() if len(v) else np.nan)
            ax.bar(x + (i - (len(sources) - 1) / 2) * width, means, width, yerr=scale_error_bars(means, stds),
                   capsize=3, label=source)
        ax.set_xticks(x, shapes, rotation=20 if len(shapes) > 6 else 0)
        ax.set_ylim(0, 6.2)
        ax.set_yticks([1, 2, 3, 4, 5])
        ax.set_ylabel("rating (1-5)")
        ax.set_title(QUESTION_TITLES.get(q, q), fontsize=11)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=9, ncol=len(sources), loc="upper center")
    if title:
        fig.suptitle(title, fontsize=12)
    fig.text(0.01, 0.005, "bars: mean of individual answers; error bars: ± population std, cut at the 1..5 scale",
             fontsize=8)
    margins(fig, len(questions), 1, top=0.8 if title else 0.4, bottom=0.75)
    path = Path(path)
    _save(fig, path)
    return path


def trajectory_fits(steps, path: str | Path, *, metric: str, ncols: int = 4) -> list[dict]:
    """Score vs step of ``metric``: a panel per shape, a least-squares line and a colour per source (a
    marker per template where there are several), each line's slope and R² in its panel's legend
    (evaluation.plots.draw_series, as `sculpt plot clip-fits` draws it); saves a PNG at ``path`` and
    returns one record per line."""
    from evaluation.plots import draw_series

    name = METRIC_NAMES.get(metric, metric)
    return draw_series(series(steps, metric), [path], metric=metric, label=name,
                       title=f"{name} score vs step, a line per source", ncols=ncols)


def _final_view(trial_dir: Path) -> Path | None:
    """The trial's largest final iso view (what raters see), else its largest final view of any camera."""
    views = sorted((trial_dir / "final").glob("view_*_*.png"), key=lambda p: int(p.stem.rsplit("_", 1)[-1]))
    iso = [p for p in views if p.name.startswith("view_iso_")]
    return (iso or views or [None])[-1]


def sculpture_grid(scores: list[dict], path: str | Path, sources: list[str], labels: dict | None = None,
                   cell: int = 200) -> Path | None:
    """A picture of every final sculpture: shapes as rows (the paper's order first), sources as columns,
    the lowest-seed trial of each pair, from the trial folder next to each scores.json. None when no
    trial has a final view."""
    from PIL import Image, ImageDraw

    from pipeline.trial.ratings import shape_order, source_label

    picked: dict[tuple[str, str], tuple] = {}
    for s in scores:
        if s["source"] not in sources:
            continue
        view = _final_view(Path(s["_file"]).parent)
        key = (s["shape"], s["source"])
        seed = s.get("seed") if isinstance(s.get("seed"), int) else 0
        if view is not None and (key not in picked or seed < picked[key][0]):
            picked[key] = (seed, view)
    if not picked:
        return None
    shapes = shape_order(s for s, _ in picked)
    head_h, left_w, pad = 28, 110, 4
    img = Image.new("RGB", (left_w + len(sources) * (cell + pad), head_h + len(shapes) * (cell + pad)), "white")
    draw = ImageDraw.Draw(img)
    for j, source in enumerate(sources):
        draw.text((left_w + j * (cell + pad) + 6, 8), source_label(source, labels), fill="black")
    for i, shape in enumerate(shapes):
        y = head_h + i * (cell + pad)
        draw.text((6, y + cell // 2 - 6), shape, fill="black")
        for j, source in enumerate(sources):
            x = left_w + j * (cell + pad)
            if (shape, source) in picked:
                seed, view = picked[(shape, source)]
                with Image.open(view) as im:
                    img.paste(im.convert("RGB").resize((cell, cell)), (x, y))
                draw.text((x + 4, y + cell - 14), f"seed {seed}", fill="gray")
            else:
                draw.rectangle([x, y, x + cell - 1, y + cell - 1], outline="lightgray")
                draw.text((x + 8, y + cell // 2 - 6), "no trial", fill="gray")
    path = Path(path)
    img.save(path, format="PNG", compress_level=3)
    return path
