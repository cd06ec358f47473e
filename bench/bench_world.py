"""`sculpt bench world [--preset ci|default|fine]`: seconds per grasp and per ball placement, compile times.

The scene is a typical sculpture of 15 balls (a 3 x 3 base, a plus on it, one on top). grasp_s is the
median over several different grasps, each from the same built scene; place_s over the 15 placements
(after one warm-up world). compile_cold_s / compile_warm_s: the first kernel launch in a fresh process
with an empty / a warm offline cache; start_warm_s: that process's whole time to its first settled ball.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.harness import BenchResult

DEFAULT_PRESET = "ci"
SCULPTURE = ([(i, j, 0) for i in (1, 2, 3) for j in (1, 2, 3)]
             + [(2, 2, 1), (1, 2, 1), (3, 2, 1), (2, 1, 1), (2, 3, 1)] + [(2, 2, 2)])
GRASPS = [(0.0, 0.0, 0.012, 0.0, 0.02), (0.0, 0.0, 0.02, 0.5, 0.015), (0.015, 0.0, 0.015, 1.2, 0.008),
          (-0.01, 0.01, 0.012, -0.8, 0.012), (0.0, -0.015, 0.01, 0.0, 0.01)]
_REPO = Path(__file__).resolve().parents[1]


def _probe(preset: str) -> dict:
    """In this (fresh) process: seconds to import, start Taichi, first kernel launch (compile or cache load)."""
    t0 = time.perf_counter()
    from pipeline.world.base import make_world

    world = make_world("sim", preset=preset, seed=0)
    t1 = time.perf_counter()
    world.solver.run(1)
    t2 = time.perf_counter()
    world.place_ball((2, 2, 0))
    return {"init_s": t1 - t0, "first_launch_s": t2 - t1, "to_first_ball_s": time.perf_counter() - t0}


def _probe_subprocess(preset: str, cache: str | None) -> dict:
    env = dict(os.environ)
    if cache:
        env["CLAYSCULPT_TAICHI_CACHE"] = cache
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "bench.bench_world", "--probe", preset], cwd=_REPO, env=env,
                         capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_s"] = wall
    return res


def run(preset: str | None = DEFAULT_PRESET, runs: int = 5) -> BenchResult:
    from rich.console import Console

    from pipeline.world.base import Grasp
    from pipeline.world.base import make_world

    preset = preset or DEFAULT_PRESET
    console = Console(stderr=True)
    result = BenchResult("world", preset)

    console.print(f"[bold]bench world[/] {preset}: cold compile (empty cache) ...")
    with tempfile.TemporaryDirectory(prefix="taichi-cold-") as tmp:
        cold = _probe_subprocess(preset, tmp)
    console.print(f"  cold first launch {cold['first_launch_s']:.1f} s; warm starts ...")
    warm = [_probe_subprocess(preset, None) for _ in range(max(1, min(runs, 3)))]
    result.add("compile_cold_s", [cold["first_launch_s"]])
    result.add("compile_warm_s", [w["first_launch_s"] for w in warm])
    result.add("start_warm_s", [w["process_s"] for w in warm])

    console.print("  building the 15-ball sculpture ...")
    make_world("sim", preset=preset, seed=1).place_ball((2, 2, 0))  # warm-up
    world = make_world("sim", preset=preset, seed=0)
    place = []
    for cell in SCULPTURE:
        t0 = time.perf_counter()
        world.place_ball(cell)
        place.append(time.perf_counter() - t0)
    result.add("place_s", place)
    snap = world.snapshot()
    world.grasp(Grasp(*GRASPS[0]))  # warm-up
    grasp_s, rate = [], []
    for r in range(runs):
        world.restore(snap)
        steps = world.substeps_run
        t0 = time.perf_counter()
        world.grasp(Grasp(*GRASPS[r % len(GRASPS)]))
        dt = time.perf_counter() - t0
        grasp_s.append(dt)
        rate.append((world.substeps_run - steps) / dt)
    result.add("grasp_s", grasp_s)
    result.add("substeps_per_s", rate)
    result.notes = {"particles": int(world.solver.n), "grid": world.config.grid_n, "balls": len(SCULPTURE),
                    "dt_s": world.config.dt, "substeps_per_grasp": world.history[-1]["substeps"],
                    "cpu_count": os.cpu_count(), "load_avg": list(os.getloadavg()),
                    "world_config": world.config.to_dict()}
    return result


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--probe":
        print(json.dumps(_probe(sys.argv[2])))
    else:
        print("usage: python -m bench.bench_world --probe PRESET  (use `sculpt bench world` otherwise)")
        sys.exit(2)
