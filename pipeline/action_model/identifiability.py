"""How well a grasp dataset's before/after clouds pin down the grasp: a geometric reference, no learning.

Given the true grasp point, the closing direction is estimated as the direction of greatest width
loss through it (the clay's extent along a horizontal line through the point, before minus after,
over directions every ``step_deg``), and the fingertip distance as the width after the grasp along the
true direction of what the collection measured d against (``CollectConfig.width_of``: the clay's local
width, or the selected cluster's own extent). Their errors against the recorded actions say how much of (rz, d) the
observations carry at all, in the units Table 1 reports (normalised MSE), beside the MSE of always
predicting the mean. A learned model sees less than this reference is given (it must also find the
grasp point), so the reference is a guide to what is reachable, not a bound.

Three views of the same tuples (``VIEWS``), each what one kind of model input holds:

- ``clay``: the whole clay before and after, the closing direction through the true grasp point (what
  Full and Context see, given the grasp point; the d estimate as above);
- ``cluster``: the selected cluster before and its re-perceived region after (the Cluster and Flow
  representations' clouds), the closing direction as the direction along which the cloud's horizontal
  extent fell most (through the true point the slab of a 15-20 mm cluster is thinner than its
  perception's scatter, and did worse);
- ``region``: the selected cluster before and the same region of the clay after (the points after nearest
  the selected cluster's centroid among the state's cluster centroids, not re-clustered: the goal
  experiment's ``evaluate.region_points``), the same estimate.

Beside the width-after estimate of d, ``d_mse_from_size`` is what the state alone says about it: d as a
line (two parameters fitted on the assessed tuples themselves) in the extent along the true closing
axis of what the collection measured d against, before the grasp.

    sculpt train identifiability --data runs/grasps-default [--split test] [--every 1] [--view cluster]
        [--results reports/table1/results.json --representation cluster]   # adds the reachable ratio
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pipeline.world.base import ACTION_BOUNDS

from .grasp_data import d_reference_width, local_width

VIEWS = ("clay", "cluster", "region")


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
    view: str = "clay"
    d_mse_from_size: float | None = None  # d as a fitted line in the state's extent along the axis (None: not had)


def rz_by_width_loss(state: np.ndarray, goal: np.ndarray, point: np.ndarray, step_deg: float = 5.0) -> float:
    """The horizontal direction (radians in [-pi/2, pi/2)) along which the clay lost most width through
    ``point`` between ``state`` and ``goal`` clouds (M, 3) in metres."""
    angles = np.radians(np.arange(-90.0, 90.0, step_deg))
    loss = [local_width(state, point, a) - local_width(goal, point, a) for a in angles]
    return float(angles[int(np.argmax(loss))])


def rz_by_extent_loss(state: np.ndarray, goal: np.ndarray, step_deg: float = 5.0) -> float:
    """The horizontal direction (radians in [-pi/2, pi/2)) along which a cloud's whole horizontal extent fell
    most between ``state`` and ``goal`` (M, 3) metres: the direction estimate with no grasp point."""
    angles = np.radians(np.arange(-90.0, 90.0, step_deg))
    u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    spread = lambda c: np.ptp(np.asarray(c, np.float64)[:, :2] @ u.T, axis=0)  # noqa: E731
    return float(angles[int(np.argmax(spread(state) - spread(goal)))])


def _line_fit_residuals(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    X = np.stack([x, np.ones_like(x)], axis=1)
    return y - X @ np.linalg.lstsq(X, y, rcond=None)[0]


def wrapped_rz_error(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Angle differences (radians) modulo pi (a parallel gripper's closing axis has no sign), in [-pi/2, pi/2)."""
    return (np.asarray(est) - np.asarray(true) + math.pi / 2) % math.pi - math.pi / 2


def _view_clouds(ds, view: str):
    """Per tuple (state cloud, goal cloud, the state's selected cluster or None) of one view."""
    if view == "clay":
        selected = ds.selected_pairs()[0] if hasattr(ds, "state_clusters") else None
        for i, (s, g) in enumerate(ds.full_pairs()):
            yield s, g, (selected[i] if selected is not None else None)
        return
    if not hasattr(ds, "state_clusters"):
        raise ValueError(f"view '{view}' needs a grasp set with clusters (a GraspDataset)")
    from .evaluate import region_points  # the goal experiment's same region

    before, after = ds.selected_pairs()
    for i, (_, g) in enumerate(ds.full_pairs()):
        goal = after[i] if view == "cluster" else region_points(g, ds.state_clusters[i].mean(1), int(ds.selected[i]))
        yield before[i], goal, before[i]


def assess(ds, every: int = 1, step_deg: float = 5.0, view: str = "clay") -> Identifiability:
    """The geometric reference on every ``every``-th tuple of a GraspDataset in one of ``VIEWS`` (module
    docstring; 'clay' needs only whole-clay pairs, the others the dataset's clusters)."""
    if view not in VIEWS:
        raise ValueError(f"unknown view '{view}'. Available: {', '.join(VIEWS)}")
    actions = np.asarray(ds.actions, np.float64)
    width_of = getattr(getattr(ds, "config", None), "width_of", "clay")
    after_clusters = ds.selected_pairs()[1] if width_of == "cluster" and view == "clay" else None
    rz_est, width_after, size, keep = [], [], [], []
    for i, (s, g, cluster_before) in enumerate(_view_clouds(ds, view)):
        if i % every:
            continue
        a = actions[i]
        if view == "clay":
            rz_est.append(rz_by_width_loss(s, g, a[:3], step_deg))
            # after the grasp, what the collection drew d against (the clay, or the selected region itself)
            cluster = after_clusters[i] if after_clusters is not None else None
            width_after.append(d_reference_width(width_of, g, cluster, a[:3], a[3]))
            if cluster_before is not None or width_of != "cluster":  # what d was drawn against, before
                size.append(d_reference_width(width_of, s, cluster_before, a[:3], a[3]))
        else:  # the view holds the cluster alone: its own extents
            rz_est.append(rz_by_extent_loss(s, g, step_deg))
            width_after.append(d_reference_width("cluster", g, g, a[:3], a[3]))
            size.append(d_reference_width("cluster", s, s, a[:3], a[3]))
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
    from_size = None
    if len(size) == len(keep):
        from_size = float(((_line_fit_residuals(np.array(size), a[:, 4]) / d_half) ** 2).mean())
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
        view=view,
        d_mse_from_size=from_size,
    )


def reachable_ratio(random_test_mse: float, xyz_mse: tuple[float, float, float], ref: Identifiability) -> float:
    """Random's test MSE over the test MSE of a model that found the grasp point as a learned row did
    (its x, y, z MSEs) and rz and d as well as the reference ``ref`` (its best d estimate: width after,
    the state's size, or the mean): the Table 1 ratio the view's observations would support."""
    d = min(v for v in (ref.d_mse, ref.d_mse_from_size, ref.d_mse_of_mean) if v is not None)
    total = float(sum(xyz_mse)) + ref.rz_mse + d
    return float(random_test_mse) / (total / 5.0)
