"""`sculpt world demo --out DIR` (a short scripted trial of the clay world), `sculpt world presets`, and
`sculpt world coupling` (the drag test that says when two bodies of simulated clay are one piece)."""

from __future__ import annotations

import argparse
import math
import sys
import time

from pipeline.cli.options import add_world_options
from pipeline.common.errors import InputError
from pipeline.world.base import DEFAULT_PRESET

# The demo: a plus of five balls with one stacked on its centre, then two grasps and a press.
DEMO_CELLS = [(2, 2, 0), (1, 2, 0), (3, 2, 0), (2, 1, 0), (2, 3, 0), (2, 2, 1)]
DEMO_GRASPS = [
    {"x": 0.0, "y": 0.0, "z": 0.012, "rz": 0.0, "d": 0.02},  # squeeze the plus's x arms toward the centre
    {"x": 0.0, "y": 0.012, "z": 0.01, "rz": math.pi / 4, "d": 0.008},  # a diagonal pinch of the +y arm
]
DEMO_PRESSES = [
    {"x": 0.0, "y": 0.0, "z": 0.014, "rz": 0.0},  # press the stacked centre down
]
VIEWS = [("top", 224), ("iso", 224), ("iso", 512)]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("world", help="the clay world alone: a scripted demo trial, the presets")
    wsub = p.add_subparsers(dest="world_command", metavar="WORLD_COMMAND")
    wsub.required = True
    demo = wsub.add_parser("demo", help="place six balls, do two grasps and a press, write a complete trial directory")
    demo.add_argument("--out", required=True, help="trial directory to create")
    add_world_options(demo)
    demo.add_argument("--resume", action="store_true",
                      help="continue a demo trial in --out that was cut short (the simulation is replayed)")
    demo.set_defaults(func=_demo)
    pr = wsub.add_parser("presets", help="list the world presets, or print one's full config as JSON")
    pr.add_argument("name", nargs="?", help="a preset to print")
    pr.set_defaults(func=_presets)
    co = wsub.add_parser("coupling", help="the drag test (pipeline.world.coupling): how much of a dragged ball's "
                                          "motion another ball follows at each gap, and the link that makes "
                                          "two bodies one piece; JSON")
    co.add_argument("--preset", default=DEFAULT_PRESET,
                    help="world preset: ci, default or fine (pipeline/world/presets/*.json)")
    co.set_defaults(func=_coupling)


def _presets(args: argparse.Namespace) -> int:
    from pipeline.common.io import dumps
    from pipeline.world.config import load_preset, preset_names

    if args.name:
        print(dumps(load_preset(args.name).to_dict(), indent=2))
    else:
        for name in preset_names():
            cfg = load_preset(name)
            print(f"{name:<10} grid {cfg.grid_n}^3, dx {cfg.dx * 1000:.2f} mm, dt {cfg.dt * 1e6:.0f} us, "
                  f"{cfg.particles_per_ball} particles per ball")
    return 0


def _coupling(args: argparse.Namespace) -> int:
    import json

    from pipeline.world.config import load_preset
    from pipeline.world.coupling import HALF, coupling_link, coupling_sweep

    cfg = load_preset(args.preset)
    drags = coupling_sweep(cfg)
    print(json.dumps({"preset": cfg.name, "dx_mm": round(cfg.dx * 1000, 3), "share_at_link": HALF,
                      "link_mm": round(coupling_link(cfg) * 1000, 3),
                      "drags": [{"centre_distance_mm": round(d.centre_distance * 1000, 3),
                                 "gap_mm": round(d.gap * 1000, 3), "share": round(d.share, 3)} for d in drags]}))
    return 0


def _views(world) -> dict:
    images = {}
    for px in sorted({px for _, px in VIEWS}):
        cams = [c for c, p in VIEWS if p == px]
        images.update(world.render(cameras=cams, px=px))
    return images


def _clusters(capture, seed: int, writer, step: int) -> dict | None:
    try:
        from pipeline.perception import perceive
    except ModuleNotFoundError:
        return None
    try:
        return perceive(capture, seed=seed).to_npz_dict()
    except InputError as e:  # too little clay seen, e.g.: the step is still recorded, without clusters
        writer.event("perception_skipped", step=step, reason=str(e))
        return None


def _reopen(out: str, n_actions: int):
    """Reopen a cut-short demo trial: (writer, world config, seed, steps done), steps done None if complete."""
    from pipeline.trial import TrialReader, TrialWriter, layout
    from pipeline.world.config import config_from_dict

    meta = TrialReader(out).meta
    if "demo" not in meta.get("config", {}):
        raise InputError("is not a world demo trial; resume it with the command that made it", file=out)
    cfg = config_from_dict(meta["config"]["world"], source=f"{out}/trial.json:config.world")
    writer = TrialWriter.resume(out)
    steps = writer.completed_steps()
    if steps != list(range(len(steps))):
        raise InputError(f"completed steps {steps} are not 0..k-1; cannot resume", file=out)
    if len(steps) == n_actions and (writer.root / layout.FINAL_DIR / layout.DONE_MARK).exists():
        if meta.get("status") != "done":
            writer.set_status("done")
        return writer, cfg, int(meta["seed"]), None
    return writer, cfg, int(meta["seed"]), len(steps)


def _demo(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from pipeline.trial import TrialWriter
    from pipeline.world.actions import execute, from_record
    from pipeline.world.base import make_world
    from pipeline.world.config import load_preset
    from pipeline.world.mpm import SimulationDiverged

    actions = ([{"kind": "place", "cell": list(c)} for c in DEMO_CELLS]
               + [{"kind": "grasp", "grasp": g} for g in DEMO_GRASPS]
               + [{"kind": "press", "press": p} for p in DEMO_PRESSES])
    for a in actions[len(DEMO_CELLS):]:
        from_record(a).validate()
    if args.resume:
        writer, cfg, seed, done = _reopen(args.out, len(actions))
        if done is None:
            print(f"{args.out} is already complete")
            return 0
    else:
        cfg = load_preset(args.preset)
        seed = args.seed
        config = {"world": cfg.to_dict(), "demo": {"cells": [list(c) for c in DEMO_CELLS], "grasps": DEMO_GRASPS,
                                                   "presses": DEMO_PRESSES}}
        writer = TrialWriter.create(args.out, prompt="world demo: a plus of clay balls, two grasps", seed=seed,
                                    config=config, source="demo", shape="plus", backends={"world": "sim"})
        writer.write_plan({"prompt": "world demo", "cells": [list(c) for c in DEMO_CELLS], "iterations": [],
                           "prior": None})
        done = 0
    console = Console(stderr=True)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    try:
        with Progress(TextColumn("[bold]world demo[/] {task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=console) as progress:
            task = progress.add_task("starting the simulator", total=len(actions) + 1)
            t0 = time.perf_counter()
            world = make_world("sim", config=cfg, seed=seed)
            timings["start_s"] = time.perf_counter() - t0
            for step, action in enumerate(actions):
                if step < done:  # resuming: replay what is already recorded (deterministic), record nothing
                    progress.update(task, description=f"replaying step {step}")
                    execute(world, action)
                    progress.advance(task)
                    continue
                what = f" {tuple(action['cell'])}" if action["kind"] == "place" else ""
                progress.update(task, description=f"{action['kind']}{what}")
                t0 = time.perf_counter()
                execute(world, action)
                sim_s = time.perf_counter() - t0
                writer.event("world_action", step=step, detail=world.last_action)
                t0 = time.perf_counter()
                capture = world.observe()
                clusters = _clusters(capture, seed, writer, step)
                images = _views(world)
                writer.write_step(step, action=action, cloud=capture.points, colors=capture.colors,
                                  clusters=clusters, images=images)
                timings[f"step{step:02d}_sim_s"] = sim_s
                timings[f"step{step:02d}_record_s"] = time.perf_counter() - t0
                progress.advance(task)
            progress.update(task, description="final views")
            capture = world.observe()
            writer.write_final(cloud=capture.points, colors=capture.colors, images=_views(world))
            progress.advance(task)
    except SimulationDiverged as e:
        writer.event("error", reason=str(e))
        writer.set_status("failed", reason=str(e))
        print(f"sculpt world demo: simulation diverged: {e}", file=sys.stderr)
        return 1
    except BaseException as e:
        writer.event("error", reason=f"{type(e).__name__}: {e}")
        writer.set_status("failed", reason=f"{type(e).__name__}: {e}")
        raise
    timings["total_s"] = time.perf_counter() - t_start
    writer.set_status("done", timings=timings)
    console.print(f"wrote {args.out} ({len(actions)} steps, {timings['total_s']:.1f} s)")
    return 0
