"""Geometric inputs and outputs of the action head, measured on the model's input clouds (no learning).

- ``profile_features``: the state's and the sub-goal's horizontal extents along ``n`` directions over
  half a turn (a parallel gripper's closing axis has no sign), their difference, and both heights. A
  squeeze narrows the clay along its closing axis and the sub-goal's narrowing is what the head must
  turn into rz; a PointNet embedding pre-trained on a distance (CD/EMD) holds no direction, so a head
  on it frozen sees none without these.
- ``relative_fingertip_distance``: the fingertip distance as a learned fraction of the clay the closing
  plates sweep (``pipeline.subgoal.grasp_check.swept_extent``'s slab: half a plate width across the axis,
  half a plate height in z, half the opening along it) at the predicted point and axis. The fraction is
  the learned part; the extent is a measurement (no gradient), so the prediction is a squeeze of the
  clay it is aimed at, whatever its size.

Clouds are (B, N, C) float tensors in metres (the first three channels xyz); actions are normalised by
``ACTION_BOUNDS`` as everywhere in the action model.
"""

from __future__ import annotations

import math

import torch

from pipeline.world.base import ACTION_BOUNDS
from pipeline.world.config import GripperConfig

# m, halves of the simulator's fingertip plate (across the closing axis, and in z) and of its full opening
PLATE_HALF_WIDTH = GripperConfig.plate_width / 2
PLATE_HALF_HEIGHT = GripperConfig.plate_height / 2
OPEN_HALF = GripperConfig.open_width / 2
MIN_SWEPT_POINTS = 3  # fewer points in the slab: the cloud's whole extent along the axis is used


def profile_dim(n_dirs: int) -> int:
    """Width of ``profile_features``' output for ``n_dirs`` directions (0: no profile)."""
    if n_dirs < 0:
        raise ValueError(f"width_profile must be >= 0, got {n_dirs}")
    return 3 * n_dirs + 2 if n_dirs else 0


def _directions(n_dirs: int, like: torch.Tensor) -> torch.Tensor:
    """(n_dirs, 2) unit vectors at angles -pi/2 + k pi / n_dirs (half a turn)."""
    a = -math.pi / 2 + torch.arange(n_dirs, dtype=like.dtype, device=like.device) * (math.pi / n_dirs)
    return torch.stack([torch.cos(a), torch.sin(a)], dim=1)


def extent_profile(cloud: torch.Tensor, n_dirs: int) -> torch.Tensor:
    """(B, N, C) metres -> (B, n_dirs): the cloud's extent (max - min of the projections) along each
    horizontal direction of ``_directions``."""
    t = cloud[..., :2] @ _directions(n_dirs, cloud).T  # (B, N, n_dirs)
    return t.amax(dim=1) - t.amin(dim=1)


def profile_features(state: torch.Tensor, goal: torch.Tensor, n_dirs: int, scale: float) -> torch.Tensor:
    """(B, N, C) x 2 metres -> (B, 3 n_dirs + 2) in model units (x ``scale``): the state's extents, the
    goal's, state minus goal (where the sub-goal narrows the clay), the state's height, the goal's."""
    ws, wg = extent_profile(state, n_dirs), extent_profile(goal, n_dirs)
    hs = (state[..., 2].amax(dim=1) - state[..., 2].amin(dim=1))[:, None]
    hg = (goal[..., 2].amax(dim=1) - goal[..., 2].amin(dim=1))[:, None]
    return torch.cat([ws, wg, ws - wg, hs, hg], dim=1) * scale


def _half_range(key: str) -> float:
    lo, hi = ACTION_BOUNDS[key]
    return (hi - lo) / 2


def grasp_point_metres(xyz: torch.Tensor, framed: bool) -> torch.Tensor:
    """Normalised grasp points (B, 3) -> metres in the input clouds' frame: absolute, or for a framed
    representation relative to its anchor (the clouds' origin there)."""
    half = torch.tensor([_half_range(k) for k in ("x", "y", "z")], dtype=xyz.dtype, device=xyz.device)
    if framed:
        return xyz * half
    lo = torch.tensor([ACTION_BOUNDS[k][0] for k in ("x", "y", "z")], dtype=xyz.dtype, device=xyz.device)
    return lo + (xyz + 1.0) * half


def swept_extent(cloud: torch.Tensor, point: torch.Tensor, rz: torch.Tensor) -> torch.Tensor:
    """(B, N, C) metres, points (B, 3) metres, rz (B,) radians -> (B,) metres: the extent along the
    closing axis of the cloud's points in the plates' slab, or of all its points where the slab holds
    fewer than MIN_SWEPT_POINTS."""
    u = torch.stack([torch.cos(rz), torch.sin(rz)], dim=1)  # (B, 2)
    v = torch.stack([-u[:, 1], u[:, 0]], dim=1)
    rel = cloud[..., :3] - point[:, None, :]
    t = (rel[..., :2] * u[:, None, :]).sum(-1)
    across = (rel[..., :2] * v[:, None, :]).sum(-1)
    inside = (across.abs() < PLATE_HALF_WIDTH) & (rel[..., 2].abs() < PLATE_HALF_HEIGHT) & (t.abs() < OPEN_HALF)
    inf = torch.tensor(float("inf"), dtype=t.dtype, device=t.device)
    slab = torch.where(inside, t, -inf).amax(1) - torch.where(inside, t, inf).amin(1)
    whole = t.amax(1) - t.amin(1)
    return torch.where(inside.sum(1) >= MIN_SWEPT_POINTS, slab, whole)


def relative_fingertip_distance(raw: torch.Tensor, xyz: torch.Tensor, rz: torch.Tensor, state: torch.Tensor,
                                fraction_range: tuple[float, float], framed: bool) -> torch.Tensor:
    """The head's raw d output (B,), its normalised grasp point (B, 3) and rz (B,), and the state cloud
    (B, N, C) metres -> normalised d (B,) in [-1, 1]: a fraction in ``fraction_range`` (sigmoid of raw)
    of the swept extent at that point and axis (measured without gradient)."""
    lo_f, hi_f = fraction_range
    if not 0 < lo_f < hi_f:
        raise ValueError(f"d_fraction_range must satisfy 0 < lo < hi, got {fraction_range}")
    with torch.no_grad():
        extent = swept_extent(state, grasp_point_metres(xyz, framed), rz * _half_range("rz"))
    d = (lo_f + (hi_f - lo_f) * torch.sigmoid(raw)) * extent
    d_lo, d_hi = ACTION_BOUNDS["d"]
    return torch.clamp(2.0 * (d - d_lo) / (d_hi - d_lo) - 1.0, -1.0, 1.0)
