"""Shape distances of the final clay to the trial's goal: Chamfer, EMD, Hausdorff, voxel IoU."""

from __future__ import annotations

from .geometry_scores import find_goal, geometry_scores
from .registry import SCORES, Score, ScoreOutput, TrialView

METRICS = ("cd", "emd", "hd", "iou")


def geometry_block(scorer, view: TrialView) -> ScoreOutput:
    def none(reason: str) -> ScoreOutput:
        return ScoreOutput(None, dict.fromkeys(METRICS), {"geometry_reason": reason})

    if not scorer.cfg.geometry.enabled:
        return none("geometry scores disabled")
    reader = view.reader
    goal_name, goal, reason = find_goal(reader.root, reader.meta, reader.shape, reader.source,
                                        scorer.cfg.geometry.prior)
    if goal is None:
        return none(reason)
    final = view.final
    state = final.clay() if final is not None else None
    if state is None:
        return none("the trial has no final clay (final/cloud.ply)")
    try:
        values = geometry_scores(state.points, goal, scorer.cfg.geometry)
    except ImportError as e:
        return none(f"pipeline.geometry.distances is not available ({e})")
    block = {"goal": goal_name, "final_from": state.origin, **values}
    return ScoreOutput(block, {k: block.get(k) for k in METRICS}, {"geometry_reason": None})


SCORES.register(Score("geometry", "geometry", METRICS, ("clay", "goal"), geometry_block))
