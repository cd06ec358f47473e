"""What every clay world agrees on (DESIGN.md): units, the placement grid, the 5D grasp, a capture.

Metres, radians, seconds. World frame: table top z = 0, +z up, workspace centred on (0, 0).
A simulator and a real robot implement the same three calls: ``observe``, ``place_ball``, ``grasp``.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from pipeline.common.errors import InputError

GRID_CELLS = 5  # cells per axis of the placement grid
CELL_SIZE = 0.015  # metres, edge of one placement cell
BALL_DIAMETER = 0.015  # metres, one clay ball per cell

# Bounds of the grasp a = (x, y, z, rz, d). Models see each dimension mapped to [-1, 1] by these.
ACTION_BOUNDS: dict[str, tuple[float, float]] = {
    "x": (-0.06, 0.06),
    "y": (-0.06, 0.06),
    "z": (0.0, 0.08),
    "rz": (-math.pi / 2, math.pi / 2),
    "d": (0.005, 0.05),
}
ACTION_KEYS = ("x", "y", "z", "rz", "d")


def check_cell(cell) -> tuple[int, int, int]:
    """Validate a grid cell (i, j, k), each an integer in 0..4."""
    try:
        i, j, k = (int(v) for v in cell)
        if any(float(v) != int(v) for v in cell):
            raise ValueError
    except (TypeError, ValueError):
        raise InputError("a cell is three integers (i, j, k)", field="cell", value=cell) from None
    for name, v in zip("ijk", (i, j, k)):
        if not 0 <= v < GRID_CELLS:
            raise InputError(f"cell index {name}={v} is outside 0..{GRID_CELLS - 1}", field="cell", value=list(cell))
    return i, j, k


def cell_center(cell) -> np.ndarray:
    """Centre of cell (i, j, k) in metres: ((i-2)*0.015, (j-2)*0.015, (k+0.5)*0.015). Returns (3,) float64."""
    i, j, k = check_cell(cell)
    half = (GRID_CELLS - 1) / 2
    return np.array([(i - half) * CELL_SIZE, (j - half) * CELL_SIZE, (k + 0.5) * CELL_SIZE])


def wrap_rz(rz: float) -> float:
    """Map an angle to the closing-axis range [-pi/2, pi/2) (a grasp is symmetric under a half turn)."""
    return (float(rz) + math.pi / 2) % math.pi - math.pi / 2


@dataclass(frozen=True)
class Grasp:
    """A parallel-gripper grasp: fingertip midpoint (x, y, z) in metres, rotation ``rz`` of the closing
    axis about +z in [-pi/2, pi/2), fingertip distance ``d`` at closure in [0.005, 0.05] m."""

    x: float
    y: float
    z: float
    rz: float
    d: float

    def validate(self) -> "Grasp":
        """Raise InputError naming the field if any value is outside ACTION_BOUNDS or not finite."""
        for key in ACTION_KEYS:
            v = getattr(self, key)
            lo, hi = ACTION_BOUNDS[key]
            if not math.isfinite(v):
                raise InputError("grasp value is not finite", field=key, value=v)
            upper_ok = v < hi if key == "rz" else v <= hi
            if not (lo <= v and upper_ok):
                raise InputError(f"grasp {key}={v:.4f} is outside [{lo:.4f}, {hi:.4f}]", field=key)
        return self

    def as_array(self) -> np.ndarray:
        """(5,) float64 in physical units, ordered x, y, z, rz, d."""
        return np.array([self.x, self.y, self.z, self.rz, self.d], dtype=np.float64)

    def normalized(self) -> np.ndarray:
        """(5,) float32 in [-1, 1] per dimension, by ACTION_BOUNDS."""
        return normalize_actions(self.as_array()[None])[0]

    @classmethod
    def from_array(cls, a) -> "Grasp":
        a = np.asarray(a, dtype=np.float64).reshape(5)
        return cls(*(float(v) for v in a))

    @classmethod
    def from_normalized(cls, a) -> "Grasp":
        """Inverse of ``normalized``; values are clipped to [-1, 1] first, rz wrapped into range."""
        phys = denormalize_actions(np.clip(np.asarray(a, dtype=np.float64).reshape(1, 5), -1, 1))[0]
        phys[3] = wrap_rz(phys[3])
        return cls.from_array(phys)

    def to_dict(self) -> dict:
        return {k: float(getattr(self, k)) for k in ACTION_KEYS}


def action_bounds_arrays() -> tuple[np.ndarray, np.ndarray]:
    """ACTION_BOUNDS as two (5,) float64 arrays, lower and upper, in ACTION_KEYS order."""
    lo = np.array([ACTION_BOUNDS[k][0] for k in ACTION_KEYS])
    hi = np.array([ACTION_BOUNDS[k][1] for k in ACTION_KEYS])
    return lo, hi


def normalize_actions(actions: np.ndarray) -> np.ndarray:
    """(B, 5) physical grasps -> (B, 5) float32 in [-1, 1] by ACTION_BOUNDS."""
    lo, hi = action_bounds_arrays()
    return (2.0 * (np.asarray(actions, dtype=np.float64) - lo) / (hi - lo) - 1.0).astype(np.float32)


def normalize_positions(points: np.ndarray) -> np.ndarray:
    """(B, 3) points in metres -> (B, 3) float32 in the normalised units of the grasp's x, y, z."""
    lo, hi = action_bounds_arrays()
    return (2.0 * (np.asarray(points, dtype=np.float64) - lo[:3]) / (hi[:3] - lo[:3]) - 1.0).astype(np.float32)


def denormalize_actions(actions: np.ndarray) -> np.ndarray:
    """(B, 5) normalised grasps in [-1, 1] -> (B, 5) float64 physical units."""
    lo, hi = action_bounds_arrays()
    return lo + (np.asarray(actions, dtype=np.float64) + 1.0) * 0.5 * (hi - lo)


@dataclass
class Capture:
    """A fused coloured point cloud of the scene, as cameras see it.

    points: (N, 3) float32, metres, world frame. colors: (N, 3) float32 in [0, 1].
    """

    points: np.ndarray
    colors: np.ndarray

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=np.float32)
        self.colors = np.asarray(self.colors, dtype=np.float32)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {self.points.shape}")
        if self.colors.shape != self.points.shape:
            raise ValueError(f"colors must be (N, 3) like points, got {self.colors.shape}")


class ClayWorld(abc.ABC):
    """The interface a clay world implements: the simulator here, a robot cell later."""

    @abc.abstractmethod
    def observe(self) -> Capture:
        """A fused capture of the scene (clay surface, table, some background), as the cameras see it."""

    @abc.abstractmethod
    def place_ball(self, cell) -> None:
        """Drop one 1.5 cm clay ball above grid cell (i, j, k); it falls until it rests on what is below."""

    @abc.abstractmethod
    def grasp(self, action: Grasp) -> None:
        """Execute a grasp: descend open above (x, y, z) rotated by rz, close to d, hold, open, retreat.

        Refuses (InputError) a grasp outside ACTION_BOUNDS or one that would hit the table, before any motion.
        """


# --- the registry of clay worlds ------------------------------------------------------------------
from pipeline.common.registry import Registry  # noqa: E402

WORLDS: Registry = Registry("clay world")


@WORLDS.register("sim")
def _make_sim(preset: str = "default", seed: int = 0, config=None) -> ClayWorld:
    """The MLS-MPM simulator (imports Taichi on first use)."""
    from .sim import SimWorld

    return SimWorld(config if config is not None else preset, seed=seed)


def make_world(name: str = "sim", **kwargs) -> ClayWorld:
    """Create a clay world by registry name ('sim', or one a robot backend registered)."""
    return WORLDS.create(name, **kwargs)
