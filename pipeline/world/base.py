"""What every clay world agrees on (DESIGN.md): units, the placement grid, the 5D grasp, the press,
a capture, and the interface a simulator or a robot implements.

Metres, radians, seconds. World frame: table top z = 0, +z up, workspace centred on (0, 0).
A simulator and a real robot implement the same calls: ``observe``, ``place_ball``, ``grasp``,
``render``, and ``press`` where the world can press (``can_press``). A world says whether a trial's
state can be rebuilt by re-executing its recorded actions from an empty world (``replayable``: the
deterministic simulator can, a robot cannot), which decides how a cut-short trial resumes.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.common.errors import InputError

GRID_CELLS = 5  # cells per axis of the placement grid
CELL_SIZE = 0.015  # metres, edge of one placement cell
# the world's preset where none is named (a trial's own default is TrialConfig.preset, the fast 'ci')
DEFAULT_PRESET = "default"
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

# Bounds of the press p = (x, y, z, rz): pad centre (x, y), height z of the pads' lower face at the bottom
# of the stroke (at least 3 mm above the table, so the press never cuts through the clay), pad rotation rz.
PRESS_BOUNDS: dict[str, tuple[float, float]] = {
    "x": (-0.06, 0.06),
    "y": (-0.06, 0.06),
    "z": (0.003, 0.08),
    "rz": (-math.pi / 2, math.pi / 2),
}
PRESS_KEYS = ("x", "y", "z", "rz")
ACTION_KINDS = ("place", "grasp", "press")  # action.json's "kind" (DESIGN.md, Actions)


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


class _Bounded:
    """validate, as_array and to_dict of an action dataclass from its KEYS and BOUNDS (rz: [lo, hi))."""

    KEYS: ClassVar[tuple[str, ...]] = ()
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = {}
    WHAT: ClassVar[str] = "action"

    def validate(self):
        """Raise InputError naming the field if any value is outside BOUNDS or not finite; returns self."""
        for key in self.KEYS:
            v = getattr(self, key)
            lo, hi = self.BOUNDS[key]
            try:
                finite = math.isfinite(v)
            except TypeError:
                finite = False
            if not finite:
                raise InputError(f"{self.WHAT} value is not a finite number", field=key, value=v)
            upper_ok = v < hi if key == "rz" else v <= hi
            if not (lo <= v and upper_ok):
                raise InputError(f"{self.WHAT} {key}={v:.4f} is outside [{lo:.4f}, {hi:.4f}]", field=key)
        return self

    def as_array(self) -> np.ndarray:
        """Its values in physical units, in KEYS order: (len(KEYS),) float64."""
        return np.array([getattr(self, k) for k in self.KEYS], dtype=np.float64)

    def to_dict(self) -> dict:
        return {k: float(getattr(self, k)) for k in self.KEYS}


@dataclass(frozen=True)
class Grasp(_Bounded):
    """A parallel-gripper grasp: fingertip midpoint (x, y, z) in metres, rotation ``rz`` of the closing
    axis about +z in [-pi/2, pi/2), fingertip distance ``d`` at closure in [0.005, 0.05] m."""

    KEYS: ClassVar[tuple[str, ...]] = ACTION_KEYS
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = ACTION_BOUNDS
    WHAT: ClassVar[str] = "grasp"

    x: float
    y: float
    z: float
    rz: float
    d: float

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


@dataclass(frozen=True)
class Press(_Bounded):
    """A press with the gripper's fingers closed: the pads, turned by ``rz`` about +z (the closing axis is
    (cos rz, sin rz, 0)), descend vertically at (x, y) until their lower face is at height ``z`` (m,
    >= 3 mm), hold, and lift. It makes clay lower and wider where a grasp makes it narrower and taller."""

    KEYS: ClassVar[tuple[str, ...]] = PRESS_KEYS
    BOUNDS: ClassVar[dict[str, tuple[float, float]]] = PRESS_BOUNDS
    WHAT: ClassVar[str] = "press"

    x: float
    y: float
    z: float
    rz: float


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
    """The interface a clay world implements: the simulator here, a robot cell later.

    Capabilities are class attributes: ``can_press`` (the world executes ``press``; sculptors use grasps
    only where it is False) and ``replayable`` (re-executing a trial's recorded actions in a fresh world
    rebuilds its state exactly, as a deterministic simulator does; a robot's trial resumes from the
    world as it stands and its last recorded capture instead).
    """

    can_press: bool = False
    replayable: bool = False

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

    def press(self, action: Press) -> None:
        """Execute a press (fingers closed, pads turned by rz, down to z at (x, y), hold, lift).

        Refuses (InputError) a press outside PRESS_BOUNDS before any motion. A world that cannot press
        keeps ``can_press = False`` and this default, which refuses every press.
        """
        raise InputError(f"the clay world {type(self).__name__} cannot press (can_press is False); "
                         "sculpt with grasps only", field="kind", value="press")

    @abc.abstractmethod
    def render(self, cameras=("top", "iso"), px: int = 224) -> dict:
        """Images of the clay as the named cameras see it: {(camera, px): (px, px, 3) uint8}. A simulator
        renders its clay; a robot returns its cameras' pictures, cropped and resized to px."""


# --- the registry of clay worlds ------------------------------------------------------------------
from pipeline.common.registry import Registry  # noqa: E402

WORLDS: Registry = Registry("clay world")


@WORLDS.register("sim")
def _make_sim(preset: str = DEFAULT_PRESET, seed: int = 0, overrides: dict | None = None, config=None) -> ClayWorld:
    """The MLS-MPM simulator (imports Taichi on first use): preset ``preset`` with dotted ``overrides``,
    or a ready WorldConfig ``config``."""
    from .config import load_preset
    from .sim import SimWorld

    return SimWorld(config if config is not None else load_preset(preset, dict(overrides or {})), seed=seed)


def make_world(name: str = "sim", *, preset: str = DEFAULT_PRESET, seed: int = 0, overrides: dict | None = None,
               **options) -> ClayWorld:
    """Create a clay world by registry name ('sim', or one a robot backend registered with
    ``@WORLDS.register(name)``): every part that needs a world (trials, dataset collection, the world
    demo, benchmarks) comes here. A factory takes ``preset``, ``seed``, ``overrides`` (dotted preset
    overrides) and its own keyword options; an unknown name raises InputError listing the registered ones."""
    factory = WORLDS.get(name)
    return factory(preset=preset, seed=seed, overrides=overrides, **options)
