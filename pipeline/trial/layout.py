"""Names inside a trial directory (DESIGN.md, 'The trial directory').

<trial>/trial.json, events.jsonl, plan.json, goal.ply, steps/0007/{cloud.ply, clusters.npz, action.json,
view_<camera>_<px>.png}, final/{cloud.ply, view_<camera>_<px>.png}, scores.json.
Images: ``view_iso_224.png`` is the isometric camera at 224 px (CLIP), ``view_iso_512.png`` for raters.
"""

from __future__ import annotations

import re

TRIAL_JSON = "trial.json"
EVENTS = "events.jsonl"
PLAN_JSON = "plan.json"
GOAL_PLY = "goal.ply"  # the smooth goal (pipeline.prior.goal); trial.json's "goal" names it, "goal_made" says how
SCORES_JSON = "scores.json"
STEPS_DIR = "steps"
FINAL_DIR = "final"
CLOUD_PLY = "cloud.ply"
CLUSTERS_NPZ = "clusters.npz"
ACTION_JSON = "action.json"
DONE_MARK = ".complete"  # written last in a step folder: a step without it was cut short

STATUSES = ("running", "done", "failed")

_IMAGE_RE = re.compile(r"^view_(?P<camera>[a-z0-9]+)_(?P<px>\d+)\.png$")


def step_name(index: int) -> str:
    """Folder name of step ``index``: 7 -> '0007'."""
    if index < 0:
        raise ValueError(f"step index must be >= 0, got {index}")
    return f"{index:04d}"


def image_name(camera: str, px: int) -> str:
    """File name of a rendered view: ('iso', 224) -> 'view_iso_224.png'."""
    if not re.fullmatch(r"[a-z0-9]+", camera):
        raise ValueError(f"camera names are lower-case letters and digits, got {camera!r}")
    return f"view_{camera}_{int(px)}.png"


def parse_image_name(name: str) -> tuple[str, int] | None:
    """'view_iso_224.png' -> ('iso', 224); None for other names."""
    m = _IMAGE_RE.match(name)
    return (m["camera"], int(m["px"])) if m else None
