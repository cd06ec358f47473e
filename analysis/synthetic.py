"""Simulated raters for a report made before any survey: ``sculpt report --scores runs/ --synthetic-raters 25``.

``--scores`` takes trial directories holding scores.json (from ``sculpt score``), or folders above
them (every ``*/scores.json`` one level down is taken, see :func:`find_trials`). The ratings of N
simulated raters for those trials are seeded and written beside the report as
``<out>-synthetic-ratings.csv``; the report's title and methods then say the ratings are synthetic,
so they are never mistaken for a survey.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng

from .scores_table import SCORES_JSON, load_many


@dataclass
class SyntheticRatings:
    """How simulated raters answer: rating = round(base[source] + item effect + rater bias + noise), clipped 1..5.

    By default no source gets its own base, so the simulation assumes no difference between sources:
    an example report must not show an effect that was put into it.
    """

    raters: int = 10
    seed: int = 0
    base: tuple[tuple[str, float], ...] = ()  # mean rating per source, e.g. (("oracle", 3.8),); others: default_base
    default_base: float = 3.0  # other sources
    item_sd: float = 0.6  # spread of the items' true ratings
    rater_sd: float = 0.4  # raters' constant leniency
    noise_sd: float = 0.7  # each answer's own noise
    quality_offset: float = -0.3  # quality is rated a little lower than prompt match


def find_trials(paths: list[str], skipped: list[str] | None = None) -> list[str]:
    """Trial directories (or scores.json files) from ``paths``, expanding folders of trials.

    With ``skipped`` (a list), a folder among several that holds no scored trial (``runs/*/`` catches
    a logs folder) is left out and named there; alone, or when nothing is left, it is an InputError."""
    out: list[str] = []
    for p in map(Path, paths):
        if p.is_file() or (p / SCORES_JSON).is_file():
            out.append(str(p))
        elif p.is_dir():
            found = sorted(str(d.parent) for d in p.glob(f"*/{SCORES_JSON}"))
            if not found and skipped is not None and len(paths) > 1:
                skipped.append(str(p))
                continue
            if not found:
                raise InputError("no scores.json in it or one level down (run `sculpt score` first)", file=str(p))
            out += found
        else:
            raise InputError("no scores.json here: no such file or directory", file=str(p))
    if not out:
        raise InputError("none of these folders holds a scored trial (run `sculpt score` first)",
                         file=", ".join(map(str, paths)))
    return out


def synthetic_ratings(scores: list[dict], path: Path, cfg: SyntheticRatings) -> Path:
    """Write a ratings CSV (DESIGN.md columns) of simulated answers to every trial's final image."""
    rng = make_rng(cfg.seed, "synthetic-ratings")
    base = dict(cfg.base)
    item_effect = {s["trial"]: rng.normal(0, cfg.item_sd) for s in scores}
    rows = []
    for r in range(cfg.raters):
        bias = rng.normal(0, cfg.rater_sd)
        for pos, i in enumerate(rng.permutation(len(scores))):
            s = scores[i]
            mu = base.get(s["source"], cfg.default_base) + item_effect[s["trial"]] + bias
            for question, offset in (("prompt", 0.0), ("quality", cfg.quality_offset)):
                rating = int(np.clip(np.rint(mu + offset + rng.normal(0, cfg.noise_sd)), 1, 5))
                rows.append([f"synthetic-{r:02d}", f"item-{s['source']}-{s['trial']}", question, rating, s["shape"],
                             s["source"], s["trial"], pos])
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rater_id", "item_id", "question", "rating", "shape", "source", "trial", "position"])
        w.writerows(rows)
    return path


def with_synthetic_ratings(trials: list[str], out: str | Path, raters: int, seed: int, force: bool,
                           title: str) -> tuple[str, str, list[str]]:
    """Simulate ``raters`` raters for ``trials`` beside the report folder ``out``: returns the ratings
    CSV written (``<out>-synthetic-ratings.csv``), the title marked SYNTHETIC and the methods' note."""
    if raters < 2:
        raise InputError("needs at least 2 raters", field="--synthetic-raters", value=raters)
    if seed < 0:
        raise InputError("the seed must be 0 or more", field="--synthetic-seed", value=seed)
    cfg = SyntheticRatings(raters=raters, seed=seed)
    out = Path(out)
    if out.exists() and not force:
        raise InputError("already exists; choose another --out or pass --force", file=str(out))
    ratings = str(synthetic_ratings(load_many(trials), out.with_name(f"{out.name}-synthetic-ratings.csv"), cfg))
    note = (f"SYNTHETIC RATINGS: the human ratings are simulated by analysis.synthetic ({cfg}), "
            f"written to {ratings}; they are not survey results and say nothing about the method.")
    return ratings, f"{title} [SYNTHETIC RATINGS]", [note]
