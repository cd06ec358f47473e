"""The CLIP score (the paper's): cosine similarity of each step's rendered view and each prompt
template, with the default template's final value as ``summary.clip``."""

from __future__ import annotations

from . import templates as T
from .registry import SCORES, Score, ScoreOutput, TrialView


def clip_header(scorer, templates) -> dict:
    """The part of a CLIP-model block that says which model and weights scored it."""
    c, w = scorer.cfg.clip, scorer.weights
    return {"available": False, "reason": None, "model": c.model,
            "pretrained": c.pretrained, "checkpoint": c.checkpoint,
            "random_weights": bool(w.random), "weights_file": w.path, "camera": scorer.cfg.camera,
            "templates": list(templates), "steps": []}


def final_score(block: dict, template: str) -> float | None:
    """The default template's score of the final state (the last step when there is no final/)."""
    steps = block.get("steps") or []
    if not block.get("available") or not steps:
        return None
    final = [s for s in steps if s["step"] == "final"] or [steps[-1]]
    return final[0]["scores"].get(template)


def clip_block(scorer, view: TrialView) -> ScoreOutput:
    cfg = scorer.cfg
    block = clip_header(scorer, cfg.clip_templates)
    block["image_px"] = cfg.image_px
    if not scorer.weights.available:
        block["reason"] = scorer.weights.reason
        return ScoreOutput(block, {"clip": None})
    with_image = [f for f in view.frames if f.image is not None]
    if not with_image:
        block["reason"] = f"the trial has no view_{cfg.camera}_*.png images"
        return ScoreOutput(block, {"clip": None})
    texts = [T.fill(t, view.shape) for t in cfg.clip_templates]
    sims = scorer.clip_scorer().score([f.image for f in with_image], texts)
    block["available"] = True
    block["steps"] = [{"step": f.step, "image": f.image.name,
                       "scores": {t: float(s) for t, s in zip(cfg.clip_templates, row)}}
                      for f, row in zip(with_image, sims)]
    missing = [f.step for f in view.frames if f.image is None]
    if missing:
        block["missing_images"] = missing
    return ScoreOutput(block, {"clip": final_score(block, cfg.clip_default)})


SCORES.register(Score("clip", "clip", ("clip",), ("images",), clip_block, timing="clip_s"))
