"""Read scores.json files (one per trial, written by evaluation) into flat rows.

``summary_rows`` gives one row per trial (``trial, shape, source, seed, clip, pointclip, llm, cd,
emd, hd, iou``); ``step_rows`` gives one row per (trial, metric, template, step) from the
``clip``/``pointclip`` trajectories, for the score-vs-step fits. A path is a trial directory
(its ``scores.json`` is read) or a scores.json file. Problems raise InputError naming the file
and the field.
"""

from __future__ import annotations

import math
from pathlib import Path

from pipeline.common.errors import InputError
from pipeline.common.io import read_json

from evaluation.metrics import METRICS, records_of
from pipeline.trial.layout import SCORES_JSON

SUMMARY_METRICS = METRICS.names()  # the registered metrics (evaluation.metrics), in their order
ROW_COLUMNS = ("trial", "shape", "source", "seed") + SUMMARY_METRICS
TRAJECTORY_METRICS = METRICS.trajectory_names()


def resolve(path: str | Path) -> Path:
    """The scores.json for ``path``: the file itself, or ``<dir>/scores.json`` for a trial directory."""
    path = Path(path)
    if path.is_dir():
        path = path / SCORES_JSON
    if not path.is_file():
        raise InputError("no scores.json here (run `sculpt score` on the trial first)", file=str(path))
    return path


def _number(value, file: str, field: str, *, integer: bool = False):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"expected {'an integer' if integer else 'a number'} or null", file=file, field=field,
                         value=value)
    if integer and not float(value).is_integer():
        raise InputError("expected an integer or null", file=file, field=field, value=value)
    return int(value) if integer else float(value)


def load_scores(path: str | Path) -> dict:
    """Read and check one scores.json; returns the dict with ``_file`` (its path) added."""
    file = resolve(path)
    data = read_json(file)
    name = str(file)
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", file=name)
    for key in ("trial", "shape", "source"):
        if not isinstance(data.get(key), str) or not data[key]:
            raise InputError("expected a non-empty string", file=name, field=key, value=data.get(key))
    summary = data.get("summary")
    if not isinstance(summary, dict):
        raise InputError("expected an object of summary metrics", file=name, field="summary", value=summary)
    for metric, record in records_of([{**data, "_file": name}]).items():
        _number(summary.get(metric), name, f"summary.{metric}", integer=record.integer)
    for metric in TRAJECTORY_METRICS:
        block = data.get(metric)
        if block is None:
            continue
        if not isinstance(block, dict) or not isinstance(block.get("steps", []), list):
            raise InputError("expected an object with a list 'steps'", file=name, field=metric)
        for i, step in enumerate(block.get("steps", [])):
            field = f"{metric}.steps[{i}]"
            if not isinstance(step, dict) or not isinstance(step.get("scores"), dict):
                raise InputError("expected {'step': int|'final', 'scores': {template: float}}", file=name, field=field)
            s = step.get("step")
            if s != "final" and (isinstance(s, bool) or not isinstance(s, int)):
                raise InputError("step must be an integer or 'final'", file=name, field=f"{field}.step", value=s)
            for template, value in step["scores"].items():
                _number(value, name, f"{field}.scores[{template!r}]")
    out = dict(data)
    out["_file"] = name
    return out


def load_many(paths) -> list[dict]:
    """Load several scores.json files; the same trial twice is an error."""
    out, seen = [], {}
    for p in paths:
        s = load_scores(p)
        key = (s["trial"], s["source"])
        if key in seen:
            raise InputError(f"trial {s['trial']!r} ({s['source']}) is also in {seen[key]}", file=s["_file"],
                             field="trial")
        seen[key] = s["_file"]
        out.append(s)
    return out


def summary_rows(scores: list[dict]):
    """One row per trial: trial, shape, source, seed and a column per metric record the files carry
    (evaluation.metrics; NaN where null)."""
    import numpy as np
    import pandas as pd

    metrics = list(records_of(scores))
    rows = []
    for s in scores:
        row = {"trial": s["trial"], "shape": s["shape"], "source": s["source"], "seed": s.get("seed")}
        for metric in metrics:
            v = s["summary"].get(metric)
            row[metric] = np.nan if v is None else float(v)
        rows.append(row)
    return pd.DataFrame(rows, columns=["trial", "shape", "source", "seed", *metrics])


def step_rows(scores: list[dict]):
    """One row per (trial, metric, template, step) of the CLIP/PointCLIP trajectories.

    Columns: trial, shape, source, metric, template, step (int), is_final (bool), score. The
    ``final`` entry repeats the last state's image, so it is left out when numbered steps exist
    (as evaluation.fits does); a trajectory with only ``final`` gives it as step 0, is_final True.
    Metrics marked unavailable are skipped.
    """
    import pandas as pd

    rows = []
    for s in scores:
        for metric in TRAJECTORY_METRICS:
            block = s.get(metric)
            if not isinstance(block, dict) or not block.get("available", True):
                continue
            steps = block.get("steps", [])
            numbered = any(st["step"] != "final" for st in steps)
            for st in steps:
                is_final = st["step"] == "final"
                if is_final and numbered:
                    continue
                for template, value in st["scores"].items():
                    if value is None:
                        continue
                    rows.append({"trial": s["trial"], "shape": s["shape"], "source": s["source"], "metric": metric,
                                 "template": template, "step": 0 if is_final else int(st["step"]),
                                 "is_final": is_final, "score": float(value)})
    return pd.DataFrame(rows, columns=["trial", "shape", "source", "metric", "template", "step", "is_final",
                                       "score"])


# scores.json blocks that say why a score is missing, and the label a reader knows it by
_BLOCKS = (("clip", "CLIP"), ("pointclip", "PointCLIP-v2"), ("llm_rating", "LLM rating"))


def missing_scores(scores: list[dict]) -> list[str]:
    """One line per score that some trials lack, with the reason each gives: 'CLIP: not computed for
    16 of 16 trials: <reason>' (the reasons scores.json records; geometry's is ``geometry_reason``)."""
    n = len(scores)
    out = []
    for key, label in (*_BLOCKS, ("geometry", "Geometry")):
        reasons: dict[str, int] = {}
        for s in scores:
            block = s.get(key)
            if key == "geometry":
                if block is None:
                    r = s.get("geometry_reason") or "not recorded"
                    reasons[r] = reasons.get(r, 0) + 1
            elif isinstance(block, dict) and not block.get("available", True):
                r = block.get("reason") or "not recorded"
                reasons[r] = reasons.get(r, 0) + 1
        for reason, k in reasons.items():
            out.append(f"{label}: not computed for {k} of {n} trials: {reason}")
    return out
