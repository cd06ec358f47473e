"""Closed-loop sub-goal reach: did each refinement action of a trial move its cluster toward the sub-goal
the reasoner asked for, and what did it change along the axes the sub-goal names?

Table 1's goal experiment asks this of synthetic sub-goals in one step from fresh states; a trial asks it
of the reasoner's own sub-goals, in the clay the pipeline actually made, with the action the pipeline
executed (the learned model's or a rule's). For each refinement action the trial's ``refine`` event holds
the Chamfer distance of the selected cluster to its sub-goal cluster before (the observation the decision
used) and after (the cluster's region in the next observation, ``stages.cluster_now``): the action
*moved toward* its sub-goal when the distance fell. Beside the distances, the cluster's extent (5-95%
quantile range) along three axes is read before, in the sub-goal, and after: the axis the modification acts
on (lengthen / shorten: its direction; thin: the horizontal perpendicular of its direction; flatten: z), a
horizontal axis across it, and the third axis; so "asked +100% along the direction, made +20%, and +35% in
height it did not ask for" is a number, not a guess.

The after cluster is a new perception (its own camera noise, warm-started clustering), so an action that
changes nothing still measures a small difference (the perception floor, ``changes.perception_floor``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError

SOURCES = ("action model", "grasp rule", "press model", "press rule")  # chosen_by labels, first words
EXTENT_QUANTILES = (0.05, 0.95)


def source_of(chosen_by: str) -> str:
    """The action's source ("action model", "grasp rule", "press model", "press rule") from a step's
    ``chosen_by`` text (its qualifiers, e.g. ", widened to the clay the plates sweep", dropped); the text
    before the first comma or parenthesis for an unknown one."""
    text = str(chosen_by or "")
    for s in SOURCES:
        if text.startswith(s):
            return s
    return text.split(",")[0].split(" (")[0].strip() or "unknown"


def modification_axes(mod) -> np.ndarray:
    """(3, 3) unit axes for ``mod`` (a pipeline.geometry.modify.Modification): the axis it acts on, a
    horizontal axis across it, and the third (their cross product)."""
    d = np.asarray(mod.direction, np.float64)
    if mod.function == "flatten":
        a = np.array([0.0, 0.0, 1.0])
        b = np.array([1.0, 0.0, 0.0])
    else:
        h = np.array([d[0], d[1], 0.0])
        if np.linalg.norm(h) < 1e-12:  # a vertical lengthen / shorten
            h = np.array([1.0, 0.0, 0.0])
        h /= np.linalg.norm(h)
        across = np.array([-h[1], h[0], 0.0])
        if mod.function == "thin":
            a, b = across, h
        else:
            a = d / np.linalg.norm(d)
            b = across
    c = np.cross(a, b)
    return np.stack([a, b, c / np.linalg.norm(c)])


def extents(cloud: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The 5-95% quantile range of ``cloud`` (P, 3) along each of ``axes`` (3, 3): (3,) metres."""
    t = (np.asarray(cloud, np.float64) - np.asarray(cloud, np.float64).mean(0)) @ np.asarray(axes).T
    lo, hi = np.quantile(t, EXTENT_QUANTILES, axis=0)
    return hi - lo


def refine_events(reader) -> dict[int, dict]:
    """{step: its event} for the refinement actions of a trial (a pipeline.trial.TrialReader) whose
    ``refine`` event holds both sub-goal distances."""
    return {int(e["step"]): e for e in reader.events()
            if e.get("kind") == "refine" and "cd_to_subgoal_after" in e and "cd_to_subgoal_before" in e}


def step_subgoal(steps: dict, step: int):
    """What refinement step ``step`` of a trial's finished ``steps`` ({index: StepRecord}) aimed at:
    (its Modification, the clusters (K, P, 3) float64 it was decided on (the step before's clusters.npz),
    the sub-goal region (P, 3) per modified cluster: its union), that clusters.npz's arrays). A step without its modification or a step
    before without clusters.npz is an error naming the file."""
    from pipeline.geometry.modify import Modification, modified_region

    action = steps[step].action
    before = steps[step - 1].clusters()
    if before is None:
        raise InputError(f"the step before step {step} has no clusters.npz", file=str(steps[step - 1].path))
    if "modification" not in action:
        raise InputError("a refinement step's action.json has no modification",
                         file=str(steps[step].path / "action.json"), field="modification")
    mod = Modification.from_record(action["modification"])
    clusters = np.asarray(before["clusters"], np.float64)
    return mod, clusters, modified_region(clusters, mod), before


def trial_reach(trial: str | Path) -> list[dict]:
    """One record per refinement action of ``trial`` whose event has both distances: {"step", "kind",
    "source", "function", "weight", "before_mm", "after_mm", "moved", "closer_pct", and the extents (mm)
    "extent_before_mm", "extent_goal_mm", "extent_after_mm" along modification_axes}. A trial directory
    without the steps the events name is an error naming the file."""
    from pipeline.perception.perceive import Perceived
    from pipeline.runner.stages import cluster_now
    from pipeline.trial import TrialReader

    reader = TrialReader(trial)
    steps = {s.index: s for s in reader.steps()}
    out = []
    for step, e in refine_events(reader).items():
        if step not in steps or step - 1 not in steps:
            raise InputError(f"the refine event names step {step}, but the trial has no finished steps "
                             f"{step - 1} and {step}", file=str(reader.root / "events.jsonl"), field="step", value=step)
        action = steps[step].action
        mod, clusters, goal, _ = step_subgoal(steps, step)
        after_z = steps[step].clusters()
        if after_z is None:
            raise InputError(f"step {step} has no clusters.npz", file=str(steps[step].path))
        perceived = Perceived.from_npz_dict(after_z)
        now = np.asarray(perceived.clusters, np.float64)
        after = np.concatenate([now[cluster_now(perceived, c)] for c in mod.indices])
        axes = modification_axes(mod)
        b, a = float(e["cd_to_subgoal_before"]), float(e["cd_to_subgoal_after"])
        out.append({"step": step, "kind": str(action.get("kind")), "source": source_of(action.get("chosen_by")),
                    "function": mod.function, "weight": float(mod.weight),
                    "before_mm": b * 1000.0, "after_mm": a * 1000.0, "moved": a < b,
                    "closer_pct": 100.0 * (1.0 - a / b) if b > 0 else 0.0,
                    "extent_before_mm": (extents(mod.region(clusters), axes) * 1000.0).tolist(),
                    "extent_goal_mm": (extents(goal, axes) * 1000.0).tolist(),
                    "extent_after_mm": (extents(after, axes) * 1000.0).tolist()})
    return out


def grouped(records: list[dict], key: str) -> dict[str, list[dict]]:
    """``records`` grouped by their ``key`` value, in first-seen order, then all of them as "all" (none: {})."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(r[key], []).append(r)
    if records:
        groups["all"] = list(records)
    return groups


def summarize_reach(records: list[dict]) -> dict[str, dict]:
    """Per source (and "all"): {"n", "moved_pct", "closer_median_pct", "by_function": {function: {"n", and
    the median relative change of the extent (%) asked ("asked_axis_pct") and made ("made_axis_pct") along
    the acted-on axis, and made across it ("made_across_pct") and along the third axis ("made_third_pct"),
    where the sub-goal asks no change}}}. Empty for no records."""
    out = {}
    for name, rs in grouped(records, "source").items():
        by_fn = {k: v for k, v in grouped(rs, "function").items() if k != "all"}
        out[name] = {"n": len(rs), "moved_pct": 100.0 * float(np.mean([r["moved"] for r in rs])),
                     "closer_median_pct": float(np.median([r["closer_pct"] for r in rs])),
                     "by_function": {fn: _extent_changes(x) for fn, x in sorted(by_fn.items())}}
    return out


def _extent_changes(records: list[dict]) -> dict:
    """The median relative extent changes (%) of records of one modification function (summarize_reach)."""
    before = np.array([r["extent_before_mm"] for r in records])
    goal = np.array([r["extent_goal_mm"] for r in records])
    after = np.array([r["extent_after_mm"] for r in records])
    asked = 100.0 * (goal / np.maximum(before, 1e-9) - 1.0)
    made = 100.0 * (after / np.maximum(before, 1e-9) - 1.0)
    return {"n": len(records), "asked_axis_pct": float(np.median(asked[:, 0])),
            "made_axis_pct": float(np.median(made[:, 0])), "made_across_pct": float(np.median(made[:, 1])),
            "made_third_pct": float(np.median(made[:, 2]))}
