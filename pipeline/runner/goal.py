"""A trial's goal.ply: made once from the prior and the plan (or taken from a user's file), then reread.

The pipeline writes it for evaluation (geometry scores measure against it) and never shows it to its
reasoner; the oracle sculptor aims at it. ``TrialConfig.goal_file`` names a user's goal cloud instead
(a scan or a designed shape: .ply, .npy, or .npz with 'points'), taken as it is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.trial import TrialReader, TrialWriter

from .config import TrialConfig

GOAL_BOUND = 0.06  # m: a goal's points lie within the workspace, |x|, |y| <= this, 0 <= z <= 0.08
MIN_GOAL_POINTS = 16


def load_goal_file(path: str | Path) -> np.ndarray:
    """(N, 3) float32 metres of a user's goal file; InputError naming the file for one that does not parse,
    holds too few or non-finite points, or lies outside the workspace."""
    path = Path(path)
    if path.suffix.lower() == ".ply":
        from pipeline.common.io import read_ply

        pts = read_ply(path)[0]
    elif path.suffix.lower() in (".npy", ".npz"):
        if not path.is_file():
            raise InputError("file not found", file=str(path))
        try:
            data = np.load(path)
            pts = data["points"] if path.suffix.lower() == ".npz" else data
        except (ValueError, KeyError, OSError) as e:
            raise InputError(f"not a readable goal array ({e})", file=str(path)) from None
    else:
        raise InputError("a goal file is a .ply, .npy or .npz (key 'points') cloud", file=str(path),
                         field="goal_file", value=path.suffix)
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < MIN_GOAL_POINTS:
        raise InputError(f"a goal cloud is (N, 3) with N >= {MIN_GOAL_POINTS}", file=str(path), field="points",
                         value=list(pts.shape))
    if not np.isfinite(pts).all():
        raise InputError("the goal cloud has non-finite coordinates", file=str(path), field="points")
    bad = (np.abs(pts[:, :2]) > GOAL_BOUND).any(1) | (pts[:, 2] < -1e-4) | (pts[:, 2] > 0.08)
    if bad.any():
        raise InputError(f"{int(bad.sum())} goal points lie outside the workspace (|x|, |y| <= {GOAL_BOUND} m, "
                         f"0 <= z <= 0.08 m; metres, table at z = 0)", file=str(path), field="points",
                         value=pts[bad][0].round(4).tolist())
    return pts.astype(np.float32)


def trial_goal(cfg: TrialConfig, writer: TrialWriter, cells) -> np.ndarray:
    """The trial's goal cloud (N, 3) float32: goal.ply when the trial has recorded it, else made (the
    smooth goal of the prompt for the planned ``cells``, or ``cfg.goal_file``) and written."""
    reader = TrialReader(writer.root)
    recorded = reader.goal_cloud()
    if recorded is not None:
        return recorded
    if cfg.goal_file:
        cloud = load_goal_file(cfg.goal_file)
        made = {"method": "user file", "file": str(cfg.goal_file), "points": int(len(cloud))}
    else:
        from pipeline.prior.goal import goal_for

        goal = goal_for(cfg.prompt, cells, prior=cfg.prior, seed=cfg.seed)
        cloud, made = goal.cloud, goal.made
    writer.write_goal(cloud, made)
    return np.asarray(cloud, dtype=np.float32)
