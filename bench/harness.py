"""Timing helpers and the JSON line of `sculpt bench NAME --json` (DESIGN.md).

Figures are named with their unit: ``_s`` seconds, ``_per_s`` rates, ``_mb`` megabytes, ``_x`` ratios,
``_n`` counts, ``_pct`` percentages, ``_mm`` millimetres.
Each figure is summarised as {"median", "min", "max", "runs"} over repeated runs.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from dataclasses import dataclass, field
from typing import Callable


def summarize(values: list[float]) -> dict:
    """{"median", "min", "max", "runs"} of a list of measurements."""
    if not values:
        raise ValueError("no measurements")
    return {"median": float(statistics.median(values)), "min": float(min(values)),
            "max": float(max(values)), "runs": len(values)}


def time_call(fn: Callable[[], object], runs: int = 5, warmup: int = 1) -> list[float]:
    """Wall seconds of ``fn()`` over ``runs`` calls after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def machine() -> dict:
    import os

    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform()}


@dataclass
class BenchResult:
    """Figures of one benchmark run, each a list of measurements (or one number)."""

    bench: str
    preset: str | None
    figures: dict[str, list[float] | float] = field(default_factory=dict)
    notes: dict = field(default_factory=dict)

    def add(self, name: str, values: list[float] | float) -> None:
        suffixes = ("_s", "_per_s", "_mb", "_x", "_n", "_pct", "_mm")
        if not name.endswith(suffixes):
            raise ValueError(f"figure name {name!r} must end with a unit: {suffixes}")
        self.figures[name] = values

    def to_json(self) -> dict:
        figs = {k: summarize(v if isinstance(v, list) else [v]) for k, v in self.figures.items()}
        return {"bench": self.bench, "preset": self.preset, "figures": figs, "notes": self.notes,
                "machine": machine()}

    def table(self) -> str:
        rows = [f"{'figure':<32} {'median':>12} {'min':>12} {'max':>12} {'runs':>5}"]
        for k, v in self.to_json()["figures"].items():
            rows.append(f"{k:<32} {v['median']:>12.4g} {v['min']:>12.4g} {v['max']:>12.4g} {v['runs']:>5}")
        return "\n".join(rows)

    def json_line(self) -> str:
        return json.dumps(self.to_json())
