"""Shape distances of a trial's final cloud to its goal, where a goal is known.

The goal is, in order: trial.json's ``goal`` (a cloud file inside the trial, .ply or .npy/.npz with
key 'points': the goal.ply every pipeline and oracle trial writes, pipeline.prior.goal); or, for
'oracle' and 'template' trials made before goal.ply, the shape prior's cloud for the trial's shape
(``pipeline.prior.shape_prior(shape, name=cfg.prior).cloud``). The distances are
pipeline.geometry.distances': Chamfer (CD, the sum of both directed mean nearest distances), Earth
Mover's (EMD, exact assignment), Hausdorff (HD) and voxel IoU, all in metres, on both clouds
subsampled to the same number of points (seeded) so the exact EMD assignment applies.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import read_ply
from pipeline.common.seeding import make_rng

PRIOR_SOURCES = ("oracle", "template")


@dataclass
class GeometryConfig:
    """Shape distances against a known goal."""

    enabled: bool = True
    max_points: int = 1024  # both clouds are subsampled to min(this, their sizes) points
    seed: int = 0  # subsampling seed
    iou_voxel: float = 0.005  # voxel edge of the IoU, metres
    prior: str = "templates"  # pipeline.prior backend giving the goal of oracle/template trials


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


def find_goal(root: Path, meta: dict, shape: str, source: str,
              prior: str = "templates") -> tuple[str | None, np.ndarray | None, str | None]:
    """(goal name, (N, 3) goal cloud, reason when there is none)."""
    goal = meta.get("goal")
    if goal:
        path = (root / goal).resolve()
        if root.resolve() not in path.parents:
            raise InputError("goal must name a file inside the trial", file=str(root / "trial.json"),
                             field="goal", value=goal)
        return str(goal), load_cloud_file(path), None
    if source in PRIOR_SOURCES:
        try:
            from pipeline.prior import shape_prior
        except ImportError as e:
            return None, None, f"no goal in trial.json and pipeline.prior is not available ({e})"
        result = shape_prior(shape, name=prior)
        return f"prior:{prior}:{result.name}", np.asarray(result.cloud, dtype=np.float32), None
    return None, None, "no goal is known for this trial (no 'goal' in trial.json, source is not oracle/template)"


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
