"""The PointCLIP-v2 score: the clay's cloud projected to depth maps, scored by the same CLIP model
against each prompt template, with the default template's final value as ``summary.pointclip``."""

from __future__ import annotations

from pipeline.common.config import to_dict

from . import templates as T
from .pointclip import view_weights
from .registry import SCORES, Score, ScoreOutput, TrialView
from .score_clip import clip_header, final_score


def pointclip_block(scorer, view: TrialView) -> ScoreOutput:
    cfg = scorer.cfg
    block = clip_header(scorer, cfg.pointclip_templates)
    proj = cfg.pointclip.projection
    block.update(camera=None, views=int(proj.views), view_weights=view_weights(cfg.pointclip).tolist(),
                 projection=to_dict(proj))
    if not cfg.pointclip_enabled:
        block["reason"] = "PointCLIP-v2 scores disabled (--no-pointclip)"
        return ScoreOutput(block, {"pointclip": None})
    if not scorer.weights.available:
        block["reason"] = scorer.weights.reason
        return ScoreOutput(block, {"pointclip": None})
    with_cloud = [f for f in view.frames if f.clay() is not None]
    if not with_cloud:
        block["reason"] = f"the trial has no clay points (clay source '{cfg.clay.source}')"
        return ScoreOutput(block, {"pointclip": None})
    scorer_pc = scorer.pointclip_scorer()
    texts = [T.fill(t, view.shape) for t in cfg.pointclip_templates]
    entries = []
    n = int(cfg.pointclip_batch_clouds)
    for i in range(0, len(with_cloud), n):
        chunk = with_cloud[i:i + n]
        sims = scorer_pc.score([f.clay().points for f in chunk], texts)
        entries += [{"step": f.step, "cloud": f.clay().origin, "points": int(len(f.clay().points)),
                     "scores": {t: float(s) for t, s in zip(cfg.pointclip_templates, row)}}
                    for f, row in zip(chunk, sims)]
    block["available"] = True
    block["steps"] = entries
    missing = [f.step for f in view.frames if f.clay() is None]
    if missing:
        block["missing_clouds"] = missing
    return ScoreOutput(block, {"pointclip": final_score(block, cfg.pointclip_default)})


SCORES.register(Score("pointclip", "pointclip", ("pointclip",), ("clay",), pointclip_block, timing="pointclip_s"))
