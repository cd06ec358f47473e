"""`sculpt bench NAME [--preset P] [--runs N] [--json]`: run one benchmark from BENCHMARKS."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
from datetime import datetime, timezone
from pathlib import Path

from pipeline.common.errors import InputError
from pipeline.common.io import write_json

# name -> module with ``run(preset: str | None, runs: int) -> BenchResult`` and ``DEFAULT_PRESET``.
BENCHMARKS = {
    "world": "bench.bench_world",
    "render": "bench.bench_render",
    "geometry": "bench.bench_geometry",
    "planner": "bench.bench_planner",
    "action": "bench.bench_action",
    "eval": "bench.bench_eval",
    "trial": "bench.bench_trial",
    "shapes": "bench.bench_shapes",
    "prompts": "bench.bench_prompts",
    "analysis": "bench.bench_analysis",
}


def available() -> list[str]:
    """Benchmarks whose module exists in this checkout."""
    return [name for name, mod in BENCHMARKS.items() if importlib.util.find_spec(mod) is not None]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark (figures for BENCHMARKS.md)")
    p.add_argument("name", help="benchmark name: " + ", ".join(available()))
    p.add_argument("--preset", default=None, help="world preset (ci, default, fine) where the benchmark runs the world")
    p.add_argument("--runs", type=int, default=None, help="repetitions per figure (default: the benchmark's own)")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    p.add_argument("--out", default="bench/results", help="folder for the result JSON (default bench/results)")
    p.add_argument("--seeds", help="shapes: seeds of the trials, e.g. 0,1 or 0-2 (default 0)")
    p.add_argument("--workers", type=int, help="shapes: trials at once, local processes (default 2)")
    p.add_argument("--work", help="shapes, prompts: folder of the trials, reused when run again (default runs/bench-NAME/PRESET)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.name not in available():
        raise InputError(f"unknown benchmark '{args.name}'. Available: {', '.join(available())}")
    module = importlib.import_module(BENCHMARKS[args.name])
    kwargs = {"preset": args.preset or getattr(module, "DEFAULT_PRESET", None)}
    if args.runs is not None:
        if args.runs < 1:
            raise InputError("--runs must be 1 or more", value=args.runs)
        kwargs["runs"] = args.runs
    for opt in ("seeds", "workers", "work"):
        value = getattr(args, opt, None)
        if value is None:
            continue
        if opt not in getattr(module, "OPTIONS", ()):
            raise InputError(f"--{opt} is an option of: " + ", ".join(
                n for n, m in BENCHMARKS.items() if opt in getattr(importlib.import_module(m), "OPTIONS", ())),
                field=opt, value=value)
        if opt == "seeds":
            from pipeline.runner.batch import parse_seeds

            value = parse_seeds(value)
        elif opt == "workers" and value < 1:
            raise InputError("--workers must be 1 or more", field="workers", value=value)
        kwargs[opt] = value
    result = module.run(**kwargs)
    out = result.to_json()
    out["when"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
    out["config"] = {"name": args.name, **kwargs}
    stem = f"{args.name}-{result.preset}" if result.preset else args.name
    write_json(Path(args.out) / f"{stem}.json", out)
    print(result.table())
    if args.json:
        print(result.json_line())
    return 0
