"""Synthetic report inputs for the analysis tests: scores.json files per the evaluation schema (CLIP and
PointCLIP trajectories rising by a known slope; evaluation.synthetic.scores_json) in trial folders, and a
ratings CSV with known values."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from evaluation.synthetic import SCORE_TEMPLATES as TEMPLATES, scores_json  # noqa: F401 (re-exported)

SHAPES = ("X", "line", "flower")


def make_inputs(root: Path, n_raters: int = 6) -> tuple[list[str], Path, dict]:
    """Trial dirs with scores.json (2 trials per shape and source) and a ratings CSV; returns known values."""
    rng = np.random.default_rng(0)
    trials, known = [], {"clip": {}, "prompt": {}}
    rating_rows = []
    for source, clip0, r0 in (("pipeline", 0.27, 2), ("oracle", 0.30, 4)):
        for si, shape in enumerate(SHAPES):
            for k in range(2):
                name = f"{source}-{shape}-{k}"
                clip = clip0 + 0.01 * k + 0.001 * si
                known["clip"].setdefault((shape, source), []).append(clip)
                d = root / "trials" / name
                d.mkdir(parents=True)
                (d / "scores.json").write_text(json.dumps(scores_json(name, shape, source, 10 * si + k, clip,
                                                                      2 + (source == "oracle"))))
                trials.append(str(d))
                for r in range(n_raters):
                    p = int(np.clip(r0 + rng.integers(-1, 2), 1, 5))
                    q = int(np.clip(r0 - 1 + rng.integers(-1, 2), 1, 5))
                    known["prompt"].setdefault((shape, source), []).append(p)
                    rating_rows.append([f"rater{r}", f"item-{name}", "prompt", p, shape, source, name])
                    rating_rows.append([f"rater{r}", f"item-{name}", "quality", q, shape, source, name])
    path = root / "ratings.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rater_id", "item_id", "question", "rating", "shape", "source", "trial"])
        w.writerows(rating_rows)
    return trials, path, known
