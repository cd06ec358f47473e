"""Shape distances of the final clay to the trial's planned goal: Chamfer, EMD, Hausdorff, voxel IoU.

Every trial is measured against its own goal (evaluation.geometry_scores.find_goal: goal.ply, else
the smooth goal of plan.json's prior), whatever its source; the block says which goal was used
(``"goal": "goal.ply"`` or ``"plan.json prior"``, ``"against": "planned goal"``). Without a goal the
block is null and ``geometry_reason`` says why.
"""

from __future__ import annotations

from .geometry_scores import AGAINST, find_goal, geometry_scores
from .registry import SCORES, Score, ScoreOutput, TrialView

METRICS = ("cd", "emd", "hd", "iou")


def geometry_block(scorer, view: TrialView) -> ScoreOutput:
    def none(reason: str) -> ScoreOutput:
        return ScoreOutput(None, dict.fromkeys(METRICS), {"geometry_reason": reason})

    if not scorer.cfg.geometry.enabled:
        return none("geometry scores disabled")
    goal, reason = find_goal(view.reader)
    if goal is None:
        return none(reason)
    final = view.final
    state = final.clay() if final is not None else None
    if state is None:
        return none("the trial has no final clay (final/cloud.ply)")
    try:
        values = geometry_scores(state.points, goal.cloud, scorer.cfg.geometry)
    except ImportError as e:
        return none(f"pipeline.geometry.distances is not available ({e})")
    block = {"against": AGAINST, "goal": goal.name, "goal_template": goal.template,
             "goal_points": int(len(goal.cloud)), "final_from": state.origin, **values}
    return ScoreOutput(block, {k: block.get(k) for k in METRICS}, {"geometry_reason": None})


SCORES.register(Score("geometry", "geometry", METRICS, ("clay", "goal"), geometry_block))
