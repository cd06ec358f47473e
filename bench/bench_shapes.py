"""`sculpt bench shapes [--preset P] [--seeds 0,1] [--json]`: does refinement refine the paper's eight shapes?

For each of X, line, flower, column, pyramid, airplane, chair and pottery, and each sculptor (the
pipeline: rule-based reasoner, packaged grasp model, packaged press model beside the press rule where
one is packaged, else the press rule; ``pipeline_rule``: the same pipeline with every refinement action
from the geometric rules, in ``--work``/rule; the oracle: search toward the goal), one trial per seed is run (`sculpt trials`, local processes, resumable in ``--work``). Each
finished trial is then replayed in a fresh world from its recorded actions (the simulator is
deterministic for its seed, so this is the trial's clay) and measured on the simulator's particles:

- ``<shape>_<source>_placed_mm``: Chamfer distance (pipeline.geometry.distances.chamfer, metres ->
  mm) of the particles after the last ball is placed to the trial's goal.ply (the smooth goal);
- ``<shape>_<source>_final_mm``: the same at the end; ``<shape>_<source>_gain_pct``: 100 (1 - final /
  placed); ``<shape>_<source>_pieces_n``: pieces of clay as a viewer sees them in the final top view
  (pipeline.geometry.surface.picture_pieces: background pixels between lumps part them);
  ``<shape>_<source>_coupled_pieces_n``: connected clay pieces at the end as the simulator couples them
  (pipeline.geometry.pieces; two particles closer than pipeline.world.coupling.coupling_link, the gap
  at which the simulator moves one body of clay with another, are one piece: 6.6 mm at `ci`, 3.2 mm at
  `default`; pieces of at least a tenth of a ball);
- ``<shape>_<source>_top_bump_{placed,final}_mm`` and ``..._side_bump_...``: how much the balls still show,
  the top view's height map's and the side views' depth maps' deviation from their smoothed selves
  (pipeline.geometry.surface), after placement and at the end, and ``..._bump_drop_pct`` their fall;
- ``<shape>_<source>_actions_n``: refinement actions executed; ``<source>_trial_s``: trial wall times;
  ``pipeline_model_grasps_n`` / ``pipeline_rule_grasps_n`` / ``pipeline_presses_n``: the pipeline's
  executed grasps from the action model and from the grasp rule (where the check rejected the
  model's), and its presses, summed over shapes (mean over seeds).

Summaries (counts end in _n, percentages in _pct): ``<source>_improved_n`` shapes whose end distance
is at least 5% below the after-placement distance (per seed, then the mean over seeds);
``<source>_gain_median_pct`` the median over shapes of the seed-mean gain, ``<source>_gain_min_pct`` its
least and ``<source>_stacked_gain_min_pct`` its least over the stacked shapes (STACKED);
``<source>_top_bump_drop_median_pct`` the median over the flat shapes (FLAT) of the seed-mean top-view
bumpiness drop, ``<source>_side_bump_drop_median_pct`` the same of the side views over STACKED;
``x_pieces_<source>_n`` the X's pieces as its final top view shows them and ``x_coupled_pieces_<source>_n``
as the simulator couples them (means over seeds); ``pipeline_to_oracle_final_pct`` the pipeline's end distance over
the oracle's on the median shape (100 = equal; the median shape is the median of the per-shape
ratios of the seed-mean end distances); ``pipeline_model_to_rule_final_pct`` the same ratio of the
pipeline with its learned models over ``pipeline_rule`` (below 100: the models bring the clay closer).
The effect model's fidelity, over the pipeline's actions it judged (all shapes and seeds):
``pipeline_effect_judged_n``, ``pipeline_effect_closer_pct`` (the share that truly brought the particles
closer to goal.ply), ``pipeline_effect_true_mean_mm`` and ``pipeline_effect_predicted_mean_mm`` (the mean
true change of that distance and the mean change the model predicted of the distance it scores).
Closed-loop sub-goal reach (pipeline.action_model.reach), over all shapes and seeds, for ``pipeline`` and
``pipeline_rule`` by whose action it was (``model_grasp``, ``rule_grasp``, ``model_press``, ``rule_press``):
``<source>_reach_<who>_n`` actions, ``..._moved_pct`` the share that brought the selected cluster closer (CD)
to the reasoner's sub-goal cluster, ``..._closer_median_pct`` the median relative fall of that distance.

Notes: ``batch_s``, the wall time of this call's batch, and ``trials_reused_n``, how many of its trials were
already finished in ``--work`` and only measured (a rerun on finished trials takes seconds: its ``batch_s``
is not the trials' time; their own times are the ``*_trial_s`` figures).
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

from bench.harness import BenchResult

DEFAULT_PRESET = "ci"
OPTIONS = ("seeds", "workers", "work")  # the bench CLI's options this benchmark takes
SHAPES = ("X", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery")
SOURCES = ("pipeline", "oracle")
# the pipeline again with every refinement action from the geometric rules (grasp rule, press rule) instead of the
# learned models: measured as its own source, so the models' worth is pipeline_model_to_rule_final_pct
RULE = "pipeline_rule"
MEASURED = (*SOURCES, RULE)
IMPROVED = 0.05  # a shape counts as improved when its end distance is this share below the placed one
# whose refinement actions the sub-goal reach figures are kept for (pipeline.action_model.reach.SOURCES)
REACH_NAMES = {"action model": "model_grasp", "grasp rule": "rule_grasp", "press model": "model_press",
               "press rule": "rule_press"}
MIN_PIECE_BALLS = 0.1  # a piece holds at least this share of one ball's particles
FLAT = ("X", "line", "flower", "pyramid", "airplane")  # the top view's bumpiness is theirs
STACKED = ("column", "chair", "pottery")  # the side views' bumpiness, and the stacked gain, are theirs


def picture_pieces_of(reader) -> int | None:
    """Pieces of clay in the trial's final top view, the largest picture of it (pipeline.geometry.surface.
    picture_pieces); None where the trial has no final top view."""
    import numpy as np
    from PIL import Image

    from pipeline.geometry.surface import picture_pieces
    from pipeline.world.render import clay_mask

    tops = {px: path for (camera, px), path in reader.final_images().items() if camera == "top"}
    if not tops:
        return None
    return picture_pieces(clay_mask(np.asarray(Image.open(tops[max(tops)]).convert("RGB"))))


def surface_figures(placed, final, spacing: float) -> dict:
    """Top- and side-view bumpiness (mm, pipeline.geometry.surface) of the particles after placement and at
    the end, and their drops (%)."""
    from pipeline.geometry.surface import side_bumpiness, top_bumpiness

    out = {}
    for view, fn in (("top", top_bumpiness), ("side", side_bumpiness)):
        before, after = fn(placed, spacing) * 1000, fn(final, spacing) * 1000
        out.update({f"{view}_bump_placed_mm": before, f"{view}_bump_final_mm": after,
                    f"{view}_bump_drop_pct": 100.0 * (1.0 - after / before) if before > 0 else 0.0})
    return out


def measure_trial(trial: str | Path) -> dict:
    """Replay a finished trial in a fresh world and measure it on the particles: {"placed_mm", "final_mm",
    "gain_pct", "pieces_n", "actions_n", "model_grasps_n", "rule_grasps_n", "presses_n", "trial_s"} (module
    docstring), with its refinement actions' sub-goal reach ("reach": pipeline.action_model.reach.trial_reach)."""
    import numpy as np

    from pipeline.action_model.reach import trial_reach
    from pipeline.geometry.distances import chamfer
    from pipeline.geometry.pieces import count_pieces
    from pipeline.runner.stages import make_world
    from pipeline.runner.trial import config_of_trial
    from pipeline.trial import TrialReader
    from pipeline.world.actions import execute, recorded
    from pipeline.world.coupling import coupling_link

    reader = TrialReader(trial)
    goal = reader.goal_cloud()
    if goal is None:
        raise ValueError(f"{trial}: the trial has no goal.ply to measure against")
    goal = np.asarray(goal, np.float64)
    cfg = config_of_trial(trial)
    world = make_world(cfg)
    steps = reader.steps()
    actions = [recorded(s.action) for s in steps]
    n_place = sum(a["kind"] == "place" for a in actions)
    placed = None
    predicted, true = [], []  # the effect model's predicted change of each judged action, and the true one (mm)
    prev = None
    for i, (a, s) in enumerate(zip(actions, steps)):
        execute(world, a)
        if i < n_place - 1:
            continue
        now = chamfer(np.asarray(world.particles(), np.float64), goal)
        if i == n_place - 1:
            placed = now
            placed_particles = np.asarray(world.particles(), np.float64)
        else:
            chosen = judged_prediction(s.action)
            if chosen is not None:
                predicted.append(chosen)
                true.append((now - prev) * 1000)
        prev = now
    parts = np.asarray(world.particles(), np.float64)
    final = chamfer(parts, goal)
    pieces = count_pieces(parts, coupling_link(world.config), min_points=max(1, round(MIN_PIECE_BALLS * world.config.particles_per_ball)))
    chosen = [str(s.action.get("chosen_by") or "") for s in steps if s.action.get("kind") == "grasp"]
    seen = picture_pieces_of(reader)
    return {"placed_mm": placed * 1000, "final_mm": final * 1000, "gain_pct": 100.0 * (1.0 - final / placed),
            "coupled_pieces_n": pieces, "pieces_n": seen if seen is not None else pieces,
            **surface_figures(placed_particles, parts, world.config.particle_spacing), "actions_n": len(actions) - n_place,
            "model_grasps_n": sum(c.startswith("action model") for c in chosen),
            "rule_grasps_n": sum(c.startswith("grasp rule") for c in chosen),
            "presses_n": sum(a["kind"] == "press" for a in actions),
            "effect_predicted_mm": predicted, "effect_true_mm": true, "reach": trial_reach(trial),
            "trial_s": float(sum((reader.meta.get("timings") or {}).values()))}


def judged_prediction(action: dict) -> float | None:
    """The effect model's predicted change (mm) of the distance it scored, for the candidate a step made (its
    best-predicted one), or None where the model did not judge the step."""
    from pipeline.subgoal.effect_model import made_candidate

    best = made_candidate(action.get("effect_model"))
    return None if best is None else float(best["after_mm"] - best["before_mm"])


def summarize_rows(rows: list[dict], seeds: list[int]) -> dict[str, float]:
    """The summary figures of per-trial rows ({"shape", "source", "seed", and measure_trial's keys})."""
    out: dict[str, float] = {}
    by = {(r["shape"], r["source"]): [] for r in rows}
    for r in rows:
        by[(r["shape"], r["source"])].append(r)
    mean = lambda xs: float(sum(xs) / len(xs))  # noqa: E731
    for source in MEASURED:
        improved = [sum(1 for r in rows if r["source"] == source and r["seed"] == s
                        and r["final_mm"] <= (1 - IMPROVED) * r["placed_mm"]) for s in seeds]
        if any(r["source"] == source for r in rows):
            out[f"{source}_improved_n"] = mean(improved)
            gains = {sh: mean([r["gain_pct"] for r in rs]) for (sh, src), rs in by.items() if src == source}
            out[f"{source}_gain_median_pct"] = float(statistics.median(gains.values()))
            out[f"{source}_gain_min_pct"] = float(min(gains.values()))
            stacked = [g for sh, g in gains.items() if sh in STACKED]
            if stacked:
                out[f"{source}_stacked_gain_min_pct"] = float(min(stacked))
            for view, shapes in (("top", FLAT), ("side", STACKED)):
                drops = [mean([r[f"{view}_bump_drop_pct"] for r in rs]) for (sh, src), rs in by.items()
                         if src == source and sh in shapes and all(f"{view}_bump_drop_pct" in r for r in rs)]
                if drops:
                    out[f"{source}_{view}_bump_drop_median_pct"] = float(statistics.median(drops))
            x = by.get(("X", source))
            if x:
                out[f"x_pieces_{source}_n"] = mean([r["pieces_n"] for r in x])
                if all("coupled_pieces_n" in r for r in x):
                    out[f"x_coupled_pieces_{source}_n"] = mean([r["coupled_pieces_n"] for r in x])
    pipe = [r for r in rows if r["source"] == "pipeline"]
    for fig in ("model_grasps_n", "rule_grasps_n", "presses_n"):
        if pipe and all(fig in r for r in pipe):
            out[f"pipeline_{fig}"] = sum(r[fig] for r in pipe) / max(1, len(seeds))
    pred = [p for r in pipe for p in r.get("effect_predicted_mm", [])]
    true = [t for r in pipe for t in r.get("effect_true_mm", [])]
    if pred:
        out["pipeline_effect_judged_n"] = float(len(pred))
        out["pipeline_effect_closer_pct"] = 100.0 * sum(t < 0 for t in true) / len(true)
        out["pipeline_effect_true_mean_mm"] = mean(true)
        out["pipeline_effect_predicted_mean_mm"] = mean(pred)
    for source in ("pipeline", RULE):
        for name, value in reach_figures([x for r in rows if r["source"] == source for x in r.get("reach", [])]).items():
            out[f"{source}_{name}"] = value
    ratios = [mean([r["final_mm"] for r in by[(sh, "pipeline")]]) / mean([r["final_mm"] for r in by[(sh, "oracle")]])
              for sh in SHAPES if (sh, "pipeline") in by and (sh, "oracle") in by]
    if ratios:
        out["pipeline_to_oracle_final_pct"] = 100.0 * float(statistics.median(ratios))
    ratios = [mean([r["final_mm"] for r in by[(sh, "pipeline")]]) / mean([r["final_mm"] for r in by[(sh, RULE)]])
              for sh in SHAPES if (sh, "pipeline") in by and (sh, RULE) in by]
    if ratios:
        out["pipeline_model_to_rule_final_pct"] = 100.0 * float(statistics.median(ratios))
    return out


def reach_figures(records: list[dict]) -> dict[str, float]:
    """``reach_<who>_{n,moved_pct,closer_median_pct}`` of sub-goal reach records (REACH_NAMES: whose action)."""
    from pipeline.action_model.reach import summarize_reach

    out = {}
    for source, s in summarize_reach(records).items():
        slug = REACH_NAMES.get(source)
        if slug:
            out.update({f"reach_{slug}_n": float(s["n"]), f"reach_{slug}_moved_pct": s["moved_pct"],
                        f"reach_{slug}_closer_median_pct": s["closer_median_pct"]})
    return out


def run(preset: str | None = DEFAULT_PRESET, runs: int = 1, seeds: list[int] | None = None,
        work: str | Path | None = None, workers: int = 2, shapes: tuple[str, ...] = SHAPES) -> BenchResult:
    """The eight shapes x both sculptors x ``seeds`` at ``preset`` (``runs`` is unused: the seeds repeat)."""
    from rich.console import Console

    from pipeline.runner.batch import BatchConfig, grid, run_batch
    from pipeline.runner.config import TrialConfig

    preset = preset or DEFAULT_PRESET
    seeds = list(seeds if seeds is not None else [0])
    work = Path(work or f"runs/bench-shapes/{preset}")
    console = Console(stderr=True)
    res = BenchResult("shapes", preset)
    cfg = BatchConfig(trials=grid(list(shapes), seeds, list(SOURCES)),
                      trial=TrialConfig(preset=preset, **pipeline_models()), workers=max(1, int(workers)))
    rule_cfg = BatchConfig(trials=grid(list(shapes), seeds, ["pipeline"]),
                           trial=TrialConfig(preset=preset, grasps="rule", press_source="rule"),
                           workers=max(1, int(workers)))
    t0 = time.perf_counter()
    batches = []  # (label of the pipeline's source, batch config, its work folder, its results)
    for label, bcfg, folder in (("pipeline", cfg, work), (RULE, rule_cfg, work / "rule")):
        batches.append((label, bcfg, folder, run_batch(bcfg, folder, progress=True,
                                                       command=["sculpt", "bench", "shapes", "--preset", preset])))
    # a run on finished trials only measures them: its batch time is not theirs
    res.notes["batch_s"] = round(time.perf_counter() - t0, 1)
    res.notes["trials_reused_n"] = sum(str(r.get("reason") or "").startswith("skipped")
                                       for *_, batch in batches for r in batch)
    failed = [r for *_, batch in batches for r in batch if r["status"] != "done"]
    if failed:
        raise RuntimeError(f"{len(failed)} bench trials did not finish: {failed[:2]}")
    rows = []
    with console.status("replaying the trials to measure them on the particles") as status:
        for label, bcfg, folder, batch in batches:
            spec_of = {s.name: s for s in bcfg.trials}
            for r in batch:
                spec = spec_of[r["trial"]]
                status.update(f"measuring {r['trial']}")
                source = label if spec.source == "pipeline" else spec.source
                rows.append({"shape": spec.prompt, "source": source, "seed": spec.seed,
                             **measure_trial(folder / r["trial"])})
    for r in rows:
        key = f"{r['shape'].lower()}_{r['source']}"
        for fig in ("placed_mm", "final_mm", "gain_pct", "pieces_n", "coupled_pieces_n", "actions_n",
                    "top_bump_placed_mm", "top_bump_final_mm", "top_bump_drop_pct",
                    "side_bump_placed_mm", "side_bump_final_mm", "side_bump_drop_pct"):
            res.figures.setdefault(f"{key}_{fig}", []).append(float(r[fig]))
    for source in MEASURED:
        times = [r["trial_s"] for r in rows if r["source"] == source]
        if times:
            res.add(f"{source}_trial_s", times)
    for name, value in summarize_rows(rows, seeds).items():
        res.add(name, value)
    res.notes.update({"seeds": seeds, "work": str(work), "improved_threshold_pct": 100 * IMPROVED,
                      "action_model": cfg.trial.action_model, "press_source": cfg.trial.press_source,
                      "press_model": cfg.trial.press_model,
                      "rows": [{k: v for k, v in r.items() if k != "reach"} for r in rows]})
    return res


def pipeline_models() -> dict:
    """The pipeline's learned models as `sculpt run` picks them by default: the packaged grasp model, and
    the packaged press model (beside the press rule: press_source 'model_and_rule') where one is packaged."""
    from pipeline.cli.run_cmd import default_action_model, default_press_model

    return {"action_model": default_action_model(), "press_model": default_press_model()}
