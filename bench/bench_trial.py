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

    cfg = BatchConfig(trials=grid([PROMPT], [0, 1, 2, 3], ["oracle"]), preset="ci", executor=executor,
                      workers=workers, max_refine_steps=2)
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

    from pipeline.world.sim import SimWorld

    preset = preset or DEFAULT_PRESET
    console = Console(stderr=True)
    res = BenchResult("trial", preset)
    SimWorld(preset, seed=0).place_ball((2, 2, 0))  # warm-up: Taichi start and kernel load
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


# --- distance of finished trials to their shape's template (BENCHMARKS.md, per shape) -------------
def template_distances(trial: str | Path) -> dict:
    """How close a trial's clay is to the prior's template for its prompt, after the coarse placement
    and at the end: {"shape", "source", "cd_coarse_mm", "cd_final_mm", "iou_coarse", "iou_final",
    "grasps"}. CD: chamfer (metres -> mm) of the perceived clay points and the template cloud, in the
    world frame (no alignment: both live on the same 5 x 5 x 5 grid). IoU: of the occupied grid cells
    (pipeline.prior.base.voxelize of the clay against the template's occupancy).
    """
    import numpy as np

    from pipeline.geometry.distances import chamfer
    from pipeline.prior import shape_prior
    from pipeline.prior.base import voxelize
    from pipeline.trial import TrialReader

    r = TrialReader(trial)
    prior = shape_prior(r.prompt, name=r.meta["config"].get("prior", "templates"), seed=r.seed)
    goal = np.asarray(prior.cloud, np.float64)
    occ = np.asarray(prior.occupancy, bool)
    steps = r.steps()
    placed = [s for s in steps if s.action["kind"] == "place"]

    def measure(step) -> tuple[float, float]:
        clay = np.asarray(step.clusters()["clay"], np.float64)
        cells = voxelize(clay)
        return chamfer(clay, goal) * 1000, float((cells & occ).sum() / max(1, (cells | occ).sum()))

    cd0, iou0 = measure(placed[-1])
    cd1, iou1 = measure(steps[-1])
    return {"shape": r.prompt, "source": r.source, "cd_coarse_mm": cd0, "cd_final_mm": cd1, "iou_coarse": iou0,
            "iou_final": iou1, "grasps": sum(s.action["kind"] == "grasp" for s in steps)}


def replayed_distances(trial: str | Path, captures: int = 4) -> dict:
    """The same comparison without one capture's sensor noise: the trial's recorded actions are replayed in
    a fresh world of its config (the world is deterministic for a seed, so this is the trial's clay), and
    after the coarse placement and at the end it measures {"solid_cd_*_mm": chamfer of the simulator's
    particles (the whole clay, interior too) and the template cloud, "seen_cd_*_mm": mean chamfer of
    ``captures`` perceived captures (noise draws 0..captures-1) and the template, "solid_iou_*": IoU of
    the cells the particles occupy and the template's occupancy}.

    One capture's CD varies by 0.07 mm (X) to 0.33 mm (line) between noise draws, about what one
    refinement grasp changes, so template_distances alone cannot tell whether refinement helped.
    """
    import numpy as np

    from pipeline.common.seeding import make_rng
    from pipeline.geometry.distances import chamfer
    from pipeline.perception import PerceptionConfig, isolate_clay
    from pipeline.prior import shape_prior
    from pipeline.prior.base import voxelize
    from pipeline.runner.steps import recorded_actions
    from pipeline.runner.trial import config_of_trial, make_world
    from pipeline.trial import TrialReader
    from pipeline.world.base import Grasp
    from pipeline.world.observe import capture

    cfg = config_of_trial(trial)
    prior = shape_prior(cfg.prompt, name=cfg.prior, seed=cfg.seed)
    goal = np.asarray(prior.cloud, np.float64)
    occ = np.asarray(prior.occupancy, bool)
    actions = recorded_actions(trial)
    world = make_world(cfg)
    n_place = sum(a["kind"] == "place" for a in actions)

    def measure(tag: str) -> dict:
        parts = np.asarray(world.particles(), np.float64)
        seen = [chamfer(isolate_clay(capture(parts, make_rng(i, "bench-seen")), PerceptionConfig())[0], goal)
                for i in range(captures)]
        cells = voxelize(parts)
        return {f"solid_cd_{tag}_mm": chamfer(parts, goal) * 1000, f"seen_cd_{tag}_mm": float(np.mean(seen)) * 1000,
                f"solid_iou_{tag}": float((cells & occ).sum() / max(1, (cells | occ).sum()))}

    out: dict = {}
    obs = None
    for i, a in enumerate(actions):
        if a["kind"] == "place":
            world.place_ball(a["cell"])
        else:
            world.grasp(Grasp(**a["grasp"]))
        obs = world.observe()  # as the trial did: keeps the world's random streams where they were
        if i == n_place - 1:
            out.update(measure("coarse"))
    out.update(measure("final"))
    # the replay is the trial's clay when its last capture is the recorded one, point for point
    steps = TrialReader(trial).steps()
    recorded = steps[-1].cloud()[0] if steps else np.zeros((0, 3))
    out["replay_exact"] = bool(obs is not None and np.array_equal(np.asarray(obs.points, np.float32),
                                                                  np.asarray(recorded, np.float32)))
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m bench.bench_trial shapes DIR... [--replay]`: template_distances of every finished trial
    under DIRs; with --replay also replayed_distances (a fresh simulation per trial: minutes)."""
    import argparse
    import json

    p = argparse.ArgumentParser(prog="python -m bench.bench_trial")
    p.add_argument("what", choices=["shapes"])
    p.add_argument("dirs", nargs="+", help="batch folders of `sculpt trials` (or trial folders)")
    p.add_argument("--replay", action="store_true", help="also replay each trial and measure without sensor noise")
    args = p.parse_args(argv)
    rows = []
    for d in args.dirs:
        for tj in sorted(Path(d).glob("**/trial.json")):
            if json.loads(tj.read_text()).get("status") == "done":
                row = {"trial": tj.parent.name, **template_distances(tj.parent)}
                if args.replay:
                    row.update(replayed_distances(tj.parent))
                rows.append(row)
    for row in rows:
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
