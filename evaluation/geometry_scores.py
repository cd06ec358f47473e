"""Shape distances of a trial's final cloud to the trial's own planned goal.

The goal is the trial's, whatever made the trial (pipeline, oracle, a person's recorded captures):

1. ``goal.ply`` (the file trial.json's ``goal`` names, or ``goal.ply`` where trial.json names none):
   the smooth goal the refinement stage writes (pipeline.runner.goal.trial_goal), or a user's goal
   file the trial was run with; recorded as ``"goal": "goal.ply"`` (the file's name).
2. For older trials without it, the prior recorded in ``plan.json``: its template (``prior.name``,
   ``prior.params``) drawn and scaled to the volume of the planned cells, seeded by the trial's seed,
   exactly as pipeline.prior.goal.goal_for made goal.ply (``"goal": "plan.json prior"``).
3. Neither: no geometry, with the reason (``geometry_reason`` in scores.json).

The shape is never re-guessed from the prompt or the shape name: the template is the one plan.json
says the trial was planned from ("a dolphin" was planned from the nearest template, 'fish'; matching
the shape name 'dolphin' again would give another, 'star').

The distances are pipeline.geometry.distances': Chamfer (CD, the sum of both directed mean nearest
distances), Earth Mover's (EMD, exact assignment), Hausdorff (HD) and voxel IoU, all in metres, on
both clouds subsampled to the same number of points (seeded) so the exact EMD assignment applies.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import dumps, read_ply
from pipeline.common.seeding import make_rng
from pipeline.trial import TrialReader, layout

AGAINST = "planned goal"  # what geometry measures against, for readers of scores.json and tables
FROM_PLAN = "plan.json prior"  # the 'goal' of a goal rebuilt from plan.json's prior
TEMPLATE_BACKEND = "templates"  # the one prior whose shape plan.json records in full (name and parameters)


@dataclass
class GeometryConfig:
    """Shape distances against the trial's planned goal."""

    enabled: bool = True
    max_points: int = 1024  # both clouds are subsampled to min(this, their sizes) points
    seed: int = 0  # subsampling seed
    iou_voxel: float = 0.005  # voxel edge of the IoU, metres


@dataclass
class Goal:
    """A trial's goal cloud and where it came from."""

    cloud: np.ndarray  # (N, 3) float32 metres
    name: str  # 'goal.ply' (the goal file's name inside the trial) or FROM_PLAN
    template: str | None = None  # the prior's shape name, where known
    made: dict = field(default_factory=dict)  # how it was made (trial.json's goal_made, or the rebuild's)


def load_cloud_file(path: Path) -> np.ndarray:
    """(N, 3) float32 points of a .ply, .npy or .npz (key 'points') file."""
    if path.suffix == ".ply":
        return read_ply(path)[0]
    if path.suffix in (".npy", ".npz"):
        if not path.is_file():
            raise InputError("file not found", file=str(path))
        data = np.load(path)
        arr = data["points"] if path.suffix == ".npz" else data
        arr = np.asarray(arr, dtype=np.float32)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise InputError(f"a goal cloud must be (N, 3), got {arr.shape}", file=str(path))
        return arr
    raise InputError("a goal cloud is a .ply, .npy or .npz file", file=str(path))


def _goal_file(reader: TrialReader) -> Goal | None:
    """The goal file trial.json names (inside the trial), else goal.ply where it lies; None when neither."""
    name = reader.meta.get("goal")
    root = reader.root
    if name:
        path = (root / name).resolve()
        if root.resolve() not in path.parents:
            raise InputError("goal must name a file inside the trial", file=str(root / layout.TRIAL_JSON),
                             field="goal", value=name)
    elif (root / layout.GOAL_PLY).is_file():
        name, path = layout.GOAL_PLY, root / layout.GOAL_PLY
    else:
        return None
    made = dict(reader.meta.get("goal_made") or {})
    return Goal(load_cloud_file(path), str(name), made.get("prior"), made)


def template_prior(record: dict):
    """The pipeline.prior.PriorResult of plan.json's ``prior`` record of a template ({"name", "params",
    "backend": "templates"}): the template drawn with the recorded parameters, as TemplatePrior made it."""
    from pipeline.prior.base import PriorResult
    from pipeline.prior.goal import template_solid
    from pipeline.prior.shapes import TEMPLATES
    from pipeline.prior.templates import draw

    name = record.get("name")
    if name not in TEMPLATES:
        raise InputError(f"'{name}' is not a template of this version", field="prior.name", value=name)
    t = TEMPLATES[name]
    recorded = dict(record.get("params") or {})
    params = {k: v for k, v in recorded.items() if k != "modifiers"}  # modifiers are already applied
    params = {**t.defaults, **params}
    cloud, occ = draw(t, params)
    return PriorResult(cloud=cloud, occupancy=occ, name=name, params=recorded, score=float(record.get("score", 1.0)),
                       backend=TEMPLATE_BACKEND, solid=template_solid(t.build, params))


def plan_goal(plan: dict, seed: int) -> tuple[Goal | None, str | None]:
    """The smooth goal of plan.json's recorded prior for its planned cells (pipeline.prior.goal.goal_for's
    recipe: cells sorted, the trial's seed), or (None, reason)."""
    prior = plan.get("prior")
    if not isinstance(prior, dict) or not prior.get("name"):
        return None, ("no goal.ply, and plan.json records no prior (a plan from a goal file or a person's "
                      "captures): the planned goal is not known")
    backend = prior.get("backend", TEMPLATE_BACKEND)
    if backend != TEMPLATE_BACKEND:
        return None, (f"no goal.ply, and plan.json's prior came from '{backend}', whose shape plan.json does "
                      "not record (only its name): the planned goal is not known")
    cells = plan.get("cells") or []
    if not cells:
        return None, "no goal.ply, and plan.json plans no cells (no clay to shape the goal from)"
    key = tuple(sorted(tuple(int(v) for v in c) for c in cells))  # as goal_for memoises and passes them
    try:
        return _plan_goal(dumps(prior, sort_keys=True), key, int(seed)), None
    except ImportError as e:
        return None, f"no goal.ply, and pipeline.prior is not available to rebuild plan.json's prior ({e})"
    except InputError as e:
        return None, f"no goal.ply, and plan.json's prior gives no goal ({e})"


@lru_cache(maxsize=32)
def _plan_goal(prior_json: str, cells: tuple, seed: int) -> Goal:
    """The rebuilt goal, memoised per process (trials of one plan share it; treat the cloud as read-only)."""
    from pipeline.prior.goal import smooth_goal

    result = template_prior(json.loads(prior_json))
    goal = smooth_goal(result, [list(c) for c in cells], seed=seed)
    cloud = np.asarray(goal.cloud, dtype=np.float32)
    cloud.flags.writeable = False
    return Goal(cloud, FROM_PLAN, result.name, goal.made)


def find_goal(trial: TrialReader | str | Path) -> tuple[Goal | None, str | None]:
    """The trial's planned goal (module docstring: goal.ply, else plan.json's prior), or (None, reason)."""
    reader = trial if isinstance(trial, TrialReader) else TrialReader(trial)
    goal = _goal_file(reader)
    if goal is not None:
        return goal, None
    plan = reader.plan()
    if plan is None:
        return None, "no goal: the trial has neither goal.ply nor plan.json"
    return plan_goal(plan, reader.seed)


def _subsample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    if len(points) <= n:
        return points
    return points[np.sort(rng.choice(len(points), n, replace=False))]


def geometry_scores(final: np.ndarray, goal: np.ndarray, cfg: GeometryConfig) -> dict:
    """{"cd", "emd", "hd", "iou"} of final (N, 3) to goal (M, 3) metres, via pipeline.geometry.distances."""
    from pipeline.geometry import distances  # ImportError is handled by the caller

    if not (np.isfinite(cfg.iou_voxel) and cfg.iou_voxel > 0):
        raise InputError("must be a positive size in metres", field="geometry.iou_voxel", value=cfg.iou_voxel)

    n = int(min(cfg.max_points, len(final), len(goal)))
    rng = make_rng(cfg.seed, "geometry-subsample")
    a = _subsample(np.asarray(final, dtype=np.float32), n, rng)
    b = _subsample(np.asarray(goal, dtype=np.float32), n, rng)
    return {"cd": float(distances.chamfer(a, b)), "emd": float(distances.emd(a, b, method="exact")),
            "hd": float(distances.hausdorff(a, b)), "iou": float(distances.voxel_iou(a, b, voxel=cfg.iou_voxel)), "points": n}
