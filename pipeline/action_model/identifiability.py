"""How well a grasp dataset's before/after clouds pin down the grasp: a geometric reference, no learning.

Given the true grasp point, the closing direction is estimated as the direction of greatest width
loss through it (the clay's extent along a horizontal line through the point, before minus after,
over directions every ``step_deg``), and the fingertip distance as the width after the grasp along the
true direction of what the collection measured d against (``CollectConfig.width_of``: the clay's local
width, or the selected cluster's own extent). Their errors against the recorded actions say how much of (rz, d) the
observations carry at all, in the units Table 1 reports (normalised MSE), beside the MSE of always
predicting the mean. A learned model sees less than this reference is given (it must also find the
grasp point), so the reference is a guide to what is reachable, not a bound.

    sculpt train identifiability --data runs/grasps-default [--split test] [--every 1]
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.world.base import ACTION_BOUNDS

from .grasp_data import d_reference_width, local_width


@dataclass
class Identifiability:
    """Summary of the geometric reference over a set of tuples."""

    tuples: int
    rz_error_deg_median: float
    rz_error_deg_rms: float
    rz_mse: float  # normalised, as Table 1's rz column
    rz_mse_of_mean: float  # always predicting the mean rz
    width_after_minus_d_mm_median: float
    width_after_minus_d_mm_rms: float
    d_mse: float  # width after the grasp (less its median offset) as the estimate of d, normalised
    d_mse_of_mean: float


def rz_by_width_loss(state: np.ndarray, goal: np.ndarray, point: np.ndarray, step_deg: float = 5.0) -> float:
    """The horizontal direction (radians in [-pi/2, pi/2)) along which the clay lost most width through
    ``point`` between ``state`` and ``goal`` clouds (M, 3) in metres."""
    angles = np.radians(np.arange(-90.0, 90.0, step_deg))
    loss = [local_width(state, point, a) - local_width(goal, point, a) for a in angles]
    return float(angles[int(np.argmax(loss))])


def wrapped_rz_error(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Angle differences (radians) modulo pi (a parallel gripper's closing axis has no sign), in [-pi/2, pi/2)."""
    return (np.asarray(est) - np.asarray(true) + math.pi / 2) % math.pi - math.pi / 2


def assess(ds, every: int = 1, step_deg: float = 5.0) -> Identifiability:
    """The geometric reference on every ``every``-th tuple of a GraspDataset (whole clay before and after)."""
    actions = np.asarray(ds.actions, np.float64)
    width_of = getattr(getattr(ds, "config", None), "width_of", "clay")
    after_clusters = ds.selected_pairs()[1] if width_of == "cluster" else None
    rz_est, width_after, keep = [], [], []
    for i, (s, g) in enumerate(ds.full_pairs()):
        if i % every:
            continue
        a = actions[i]
        rz_est.append(rz_by_width_loss(s, g, a[:3], step_deg))
        # after the grasp, what the collection drew d against (the clay, or the selected region itself)
        cluster = after_clusters[i] if after_clusters is not None else None
        width_after.append(d_reference_width(width_of, g, cluster, a[:3], a[3]))
        keep.append(i)
    if not keep:
        raise ValueError("no tuples to assess")
    a = actions[keep]
    rz_half = (ACTION_BOUNDS["rz"][1] - ACTION_BOUNDS["rz"][0]) / 2
    d_half = (ACTION_BOUNDS["d"][1] - ACTION_BOUNDS["d"][0]) / 2
    err = wrapped_rz_error(np.array(rz_est), a[:, 3])
    offset = np.array(width_after) - a[:, 4]
    d_est = np.array(width_after) - np.median(offset)
    deg = np.degrees(np.abs(err))
    return Identifiability(
        tuples=len(keep),
        rz_error_deg_median=float(np.median(deg)),
        rz_error_deg_rms=float(np.sqrt((deg ** 2).mean())),
        rz_mse=float(((err / rz_half) ** 2).mean()),
        rz_mse_of_mean=float((((a[:, 3] - a[:, 3].mean()) / rz_half) ** 2).mean()),
        width_after_minus_d_mm_median=float(np.median(offset) * 1000),
        width_after_minus_d_mm_rms=float(np.sqrt((offset ** 2).mean()) * 1000),
        d_mse=float((((d_est - a[:, 4]) / d_half) ** 2).mean()),
        d_mse_of_mean=float((((a[:, 4] - a[:, 4].mean()) / d_half) ** 2).mean()),
    )
