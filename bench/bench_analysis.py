"""`sculpt bench analysis`: loading a large ratings table and a full report at the paper's survey size.

Figures:
- load_ratings_1m_s, load_ratings_1m_cpu_s: wall and CPU seconds of analysis.ratings.load_ratings on
  a 1,000,000-row ratings CSV (every row validated); target: under 5 s of CPU.
- load_ratings_1m_rowloop_s: the same rows through a per-row Python loop of the same checks (how
  load_ratings validated before it was vectorised), the baseline run in this process;
  load_ratings_1m_speedup_x: baseline / vectorised.
- report_8x3x25_s: `sculpt report` (in-process make_report, figures on, 1000 bootstrap resamples) on
  8 shapes x 3 sources x 25 raters x 2 questions, 2 trials per shape and source; target: under 30 s.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from bench.harness import BenchResult

DEFAULT_PRESET = None
ROWS = 1_000_000


def write_ratings(path: Path, n_rows: int, seed: int = 0, *, shapes=None, sources=None, raters: int = 25) -> Path:
    """A valid ratings CSV of about ``n_rows`` rows (one per rater, item and question)."""
    import pandas as pd

    from pipeline.trial.ratings import PAPER_SHAPES

    shapes = list(shapes or PAPER_SHAPES)
    sources = list(sources or ("pipeline", "oracle", "human"))
    n_items = max(1, n_rows // (2 * raters))
    rng = np.random.default_rng(seed)
    item = np.arange(n_items)
    rater = np.arange(raters)
    rr, ii = np.meshgrid(rater, item, indexing="ij")
    rr, ii = np.repeat(rr.ravel(), 2), np.repeat(ii.ravel(), 2)
    question = np.tile(np.array(["prompt", "quality"]), len(rr) // 2)
    df = pd.DataFrame({
        "rater_id": np.char.add("rater", rr.astype(str)), "item_id": np.char.add("item", ii.astype(str)),
        "question": question, "rating": rng.integers(1, 6, len(rr)),
        "shape": np.array(shapes)[ii % len(shapes)], "source": np.array(sources)[(ii // len(shapes)) % len(sources)],
    })
    df.to_csv(path, index=False)
    return path


def _row_loop_baseline(path: Path) -> None:
    """The per-row validation load_ratings did before it was vectorised (the same checks, one row at a time)."""
    from analysis.ratings import _parse_rating, read_csv_strings
    from pipeline.trial.ratings import QUESTIONS, SCALE

    df = read_csv_strings(path)
    out = []
    for rater, item, question, text in zip(df["rater_id"], df["item_id"], df["question"], df["rating"]):
        if rater == "" or item == "" or question not in QUESTIONS:
            raise ValueError("bad row")
        value = _parse_rating(text)
        if value is None or value not in SCALE:
            raise ValueError("bad rating")
        out.append(value)
    df["rating"] = out
    first: dict = {}
    for col in ("shape", "source"):
        for item, value in zip(df["item_id"], df[col]):
            if first.setdefault((col, item), value) != value:
                raise ValueError("two values")
    df.duplicated(subset=["rater_id", "item_id", "question"])


def _report_inputs(root: Path) -> tuple[Path, list[str]]:
    import json

    from evaluation.synthetic import scores_json  # schema-true synthetic scores.json

    from pipeline.trial.ratings import PAPER_SHAPES

    trials, rows = [], []
    rng = np.random.default_rng(1)
    for si, shape in enumerate(PAPER_SHAPES):
        for source, base in (("pipeline", 2.6), ("oracle", 3.4), ("human", 3.8)):
            for k in range(2):
                name = f"{source}-{shape}-{k}"
                d = root / "trials" / name
                d.mkdir(parents=True)
                (d / "scores.json").write_text(json.dumps(scores_json(name, shape, source, 100 * si + k,
                                                                      0.25 + 0.02 * k, int(round(base)))))
                trials.append(str(d))
                for r in range(25):
                    for q in ("prompt", "quality"):
                        rows.append([f"rater{r}", f"item-{name}", q, int(np.clip(round(base + rng.normal(0, 1)), 1, 5)),
                                     shape, source, name])
    import pandas as pd

    path = root / "ratings.csv"
    pd.DataFrame(rows, columns=["rater_id", "item_id", "question", "rating", "shape", "source", "trial"]).to_csv(
        path, index=False)
    return path, trials


def run(preset: str | None = DEFAULT_PRESET, runs: int = 5) -> BenchResult:
    """Run the analysis benchmark; ``preset`` is unused (no world simulation here)."""
    from analysis.ratings import load_ratings
    from analysis.report import ReportConfig, make_report

    res = BenchResult("analysis", preset)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        big = write_ratings(tmp / "big.csv", ROWS)
        wall, cpu, base = [], [], []
        for _ in range(max(1, runs)):
            t0, c0 = time.perf_counter(), time.process_time()
            df = load_ratings(big)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        assert len(df) == ROWS
        for _ in range(max(1, runs // 2)):
            t0 = time.perf_counter()
            _row_loop_baseline(big)
            base.append(time.perf_counter() - t0)
        res.add("load_ratings_1m_s", wall)
        res.add("load_ratings_1m_cpu_s", cpu)
        res.add("load_ratings_1m_rowloop_s", base)
        res.add("load_ratings_1m_speedup_x", float(np.median(base) / np.median(wall)))

        ratings, trials = _report_inputs(tmp)
        times = []
        for k in range(max(1, runs // 2)):
            t0 = time.perf_counter()
            make_report(ReportConfig(out=str(tmp / f"report{k}"), ratings=str(ratings), scores=trials,
                                     bootstrap=1000, seed=0))
            times.append(time.perf_counter() - t0)
        res.add("report_8x3x25_s", times)
    res.notes.update({"rows": ROWS, "report": "8 shapes x 3 sources x 2 trials, 25 raters x 2 questions, "
                                              "1000 bootstrap resamples, figures on"})
    return res
