"""`sculpt bench trial [--preset ci|default|fine]`: wall time of one trial and its split; Ray vs sequence.

trial_s: the wall time of one oracle trial of the paper shape 'X' (9 balls, at most 2 refinement
steps), in this process after a warm-up world (so the Taichi start and kernel load are not in it).
Its split comes from the trial's own stage timings (trial.json): planning_s, placement_s, grasps_s,
perception_s, rendering_s, oracle_search_s (the oracle's candidate grasps on world copies),
writing_s. Stages a trial did not go through (the oracle has no planner) are left out.

trials_ray_speedup_x (only where Ray is installed): a batch of 4 trials (the trial above: 'X' oracle,
seeds 0-3, at most 2 refinement steps, preset ci) on the local-process executor with one worker (in
sequence) divided by the same batch on a local Ray with 2 workers that is already running, as a Ray
cluster named by --address would be; ray_start_s is the time `ray.init` took before it, and
trials_ray_cold_speedup_x the ratio with that start counted. Both executors run up to
BatchConfig.trials_per_worker trials per worker process.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench.harness import BenchResult

DEFAULT_PRESET = "ci"
PROMPT = "X"
STAGES = ("planning", "placement", "grasps", "perception", "rendering", "oracle_search", "writing")


def _one_trial(preset: str, out: Path) -> tuple[float, dict]:
    from pipeline.runner import TrialConfig
    from pipeline.runner.trial import run_trial

    cfg = TrialConfig(prompt=PROMPT, seed=0, preset=preset, source="oracle", max_refine_steps=2)
    t0 = time.perf_counter()
    meta = run_trial(cfg, out)
    wall = time.perf_counter() - t0
    if meta["status"] != "done":
        raise RuntimeError(f"the benchmark trial failed: {meta['reason']}")
    return wall, meta["timings"]


def _batch_seconds(executor: str, workers: int, out: Path) -> float:
    from pipeline.runner.batch import BatchConfig, grid, run_batch
    from pipeline.runner.config import TrialConfig

    cfg = BatchConfig(trials=grid([PROMPT], [0, 1, 2, 3], ["oracle"]),
                      trial=TrialConfig(preset="ci", max_refine_steps=2), executor=executor, workers=workers)
    t0 = time.perf_counter()
    rows = run_batch(cfg, out, progress=False, command=["bench", "trial"])
    wall = time.perf_counter() - t0
    if any(r["status"] != "done" for r in rows):
        raise RuntimeError(f"a benchmark batch trial failed: {rows}")
    return wall


def run(preset: str | None = DEFAULT_PRESET, runs: int = 1) -> BenchResult:
    """One oracle trial of 'X' per run at ``preset``; at the ci preset also the Ray ratio (if Ray is here)."""
    import importlib.util

    from rich.console import Console

    from pipeline.world.base import make_world

    preset = preset or DEFAULT_PRESET
    console = Console(stderr=True)
    res = BenchResult("trial", preset)
    make_world("sim", preset=preset, seed=0).place_ball((2, 2, 0))  # warm-up: Taichi start and kernel load
    walls: list[float] = []
    split: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench-trial-") as tmp:
        for r in range(runs):
            with console.status(f"trial '{PROMPT}' at {preset}, run {r + 1}/{runs}"):
                wall, timings = _one_trial(preset, Path(tmp) / f"t{r}")
            walls.append(wall)
            for stage in STAGES:
                if stage in timings:
                    split.setdefault(stage, []).append(float(timings[stage]))
        res.add("trial_s", walls)
        for stage, values in split.items():
            res.add(f"{stage}_s", values)
        res.notes["trial"] = {"prompt": PROMPT, "source": "oracle", "max_refine_steps": 2}
        if preset == "ci" and importlib.util.find_spec("ray") is not None:
            import ray

            seq, on_ray, starts = [], [], []
            for r in range(runs):  # alternating, so a drift in the machine's speed hits both alike
                with console.status(f"4 trials in sequence (local executor, 1 worker), run {r + 1}/{runs}"):
                    seq.append(_batch_seconds("local", 1, Path(tmp) / f"seq{r}"))
                with console.status("starting a local Ray (2 CPUs)"):
                    t0 = time.perf_counter()
                    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
                    starts.append(time.perf_counter() - t0)
                try:
                    with console.status(f"4 trials on the running Ray (2 workers), run {r + 1}/{runs}"):
                        on_ray.append(_batch_seconds("ray", 2, Path(tmp) / f"ray{r}"))
                finally:
                    ray.shutdown()
            res.add("trials_sequence_s", seq)
            res.add("trials_ray_s", on_ray)
            res.add("ray_start_s", starts)
            res.add("trials_ray_speedup_x", [a / b for a, b in zip(seq, on_ray)])
            res.add("trials_ray_cold_speedup_x", [a / (b + c) for a, b, c in zip(seq, on_ray, starts)])
        elif preset == "ci":
            res.notes["ray"] = "Ray is not installed: no trials_ray_speedup_x (pip install 'claysculpt[ray]')"
    return res
