"""Symmetry augmentation of grasp tuples: turns about the vertical axis and mirror images.

The clay world is the same under a rotation about z and under a reflection in a vertical plane (the
table is flat, gravity is vertical, the gripper closes horizontally), so turning a whole tuple --
state, next state and grasp together -- gives another tuple the world could have produced: the grasp
point turns with the clay, rz turns by the same angle, z and d stay. A reflection in the plane
through the pivot normal to y maps y -> -y (about the pivot) and rz -> -rz.

Batches are in the model's units: clouds (B, N, C) in metres (channels 3: are displacement vectors,
turned without the pivot) and targets (B, 5) normalised by ``ACTION_BOUNDS``. x and y share one
bound, so a turn in metres is the same turn in normalised units. The pivot is the state cloud's xyz
centroid, or the origin for a framed representation (inputs and targets already relative to it).

Angles are drawn so the turned rz stays inside the data's range ``[-rz_limit, rz_limit]``
(normalised): uniform there, whatever the tuple's own rz, so the target never crosses the +-pi/2
wrap the normalised MSE cannot see through.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.common.errors import InputError
from pipeline.world.base import ACTION_BOUNDS

RZ_HALF_RANGE = (ACTION_BOUNDS["rz"][1] - ACTION_BOUNDS["rz"][0]) / 2  # radians per normalised unit
XY_HALF_RANGE = (ACTION_BOUNDS["x"][1] - ACTION_BOUNDS["x"][0]) / 2  # metres per normalised unit


@dataclass(frozen=True)
class Augmentation:
    """Which symmetries a training run draws from, per item of every batch."""

    rotate: bool = False  # a turn about the vertical axis through the pivot
    mirror: bool = False  # with probability 1/2, the mirror image in the plane normal to y
    rz_limit: float = 0.8  # normalised |rz| the turned grasps stay within (the collection's rz_limit)

    def __post_init__(self):
        if not 0 < self.rz_limit <= 1:
            raise InputError("rz_limit must be in (0, 1]", field="augment.rz_limit", value=self.rz_limit)
        if ACTION_BOUNDS["x"] != ACTION_BOUNDS["y"] or ACTION_BOUNDS["x"][0] != -ACTION_BOUNDS["x"][1]:
            raise InputError("augmentation needs x and y bounds equal and centred on 0", field="ACTION_BOUNDS")

    @property
    def active(self) -> bool:
        return self.rotate or self.mirror


def augment_batch(state: torch.Tensor, goal: torch.Tensor, target: torch.Tensor, aug: Augmentation,
                  generator: torch.Generator, framed: bool = False):
    """One random symmetry per item: (B, N, C), (B, M, C), (B, 5) -> the same shapes, transformed.

    ``framed``: pivot on the origin (inputs and the target's xyz already relative to the anchor);
    else on the state cloud's xyz centroid, the target's x, y absolute (normalised).
    """
    if not aug.active:
        return state, goal, target
    b = state.shape[0]
    dtype = state.dtype
    pivot = torch.zeros(b, 1, 2, dtype=dtype) if framed else state[..., :2].mean(dim=1, keepdim=True)
    rz = target[:, 3]
    flip = (torch.rand(b, generator=generator) < 0.5) if aug.mirror else torch.zeros(b, dtype=torch.bool)
    sign = torch.where(flip, -1.0, 1.0).to(dtype)
    rz_m = rz * sign  # after the mirror
    if aug.rotate:
        lo, hi = -aug.rz_limit - rz_m, aug.rz_limit - rz_m  # theta (normalised) keeping rz + theta in range
        theta_n = lo + (hi - lo).clamp(min=0) * torch.rand(b, generator=generator, dtype=dtype)
    else:
        theta_n = torch.zeros(b, dtype=dtype)
    theta = theta_n * RZ_HALF_RANGE
    c, s = torch.cos(theta), torch.sin(theta)

    def turn_xy(xy: torch.Tensor, about: torch.Tensor | None) -> torch.Tensor:
        """xy (B, N, 2): mirror (y -> -y about the pivot), then turn by theta about it."""
        if about is not None:
            xy = xy - about
        x, y = xy[..., 0], xy[..., 1] * sign[:, None]
        out = torch.stack([c[:, None] * x - s[:, None] * y, s[:, None] * x + c[:, None] * y], dim=-1)
        return out + about if about is not None else out

    def cloud(x: torch.Tensor) -> torch.Tensor:
        parts = [turn_xy(x[..., :2], pivot), x[..., 2:3]]
        if x.shape[-1] > 3:  # displacement vectors: no pivot
            parts += [turn_xy(x[..., 3:5], None), x[..., 5:]]
        return torch.cat(parts, dim=-1)

    xy_n = target[:, None, :2]
    pivot_n = pivot / XY_HALF_RANGE  # x, y bounds are centred on 0: metres / half range = normalised
    t_xy = turn_xy(xy_n, pivot_n)[:, 0]
    new_target = torch.cat([t_xy, target[:, 2:3], (rz_m + theta_n)[:, None], target[:, 4:]], dim=1)
    return cloud(state), cloud(goal), new_target


def rz_limit_of(targets: np.ndarray) -> float:
    """The normalised |rz| range a training set spans (augmented grasps stay within it), in (0, 1]."""
    if len(targets) == 0:
        return 1.0
    return float(min(1.0, max(1e-3, np.abs(np.asarray(targets)[:, 3]).max())))

