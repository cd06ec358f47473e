"""The clay world's configuration: material, table, gripper, grid and time step, as one dataclass.

Presets are JSON files in ``presets/`` (``ci``, ``default``, ``fine``), loaded with locked keys:
``load_preset("ci")``; adding a preset is adding a file. Units: metres, seconds, kilograms, pascals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.common.config import from_dict, load_json_config, merge, to_dict
from pipeline.common.errors import InputError

PRESET_DIR = Path(__file__).parent / "presets"
RETURN_MAPPINGS = ("cauchy_green", "hencky")


@dataclass
class MaterialConfig:
    """Elasto-plastic clay: compressible Neo-Hookean elasticity with von Mises (J2) plasticity."""

    youngs_modulus: float = 2.5e4  # E, Pa; modest so the explicit time step stays large
    poisson_ratio: float = 0.3  # nu, dimensionless
    yield_stress: float = 1.5e3  # von Mises yield stress sigma_y, Pa (perfect plasticity)
    density: float = 1500.0  # kg / m^3
    plasticity: bool = True  # False: purely elastic (springs back), for tests and comparison
    return_mapping: str = "cauchy_green"  # 'cauchy_green' (on b_e, no SVD) or 'hencky' (log strain, eigen)

    def lame(self) -> tuple[float, float]:
        """(mu, lambda) in Pa from E and nu."""
        e, nu = self.youngs_modulus, self.poisson_ratio
        return e / (2 * (1 + nu)), e * nu / ((1 + nu) * (1 - 2 * nu))

    def wave_speed(self) -> float:
        """P-wave speed sqrt((lambda + 2 mu) / rho) in m/s, which bounds the explicit time step."""
        mu, lam = self.lame()
        return math.sqrt((lam + 2 * mu) / self.density)


@dataclass
class GripperConfig:
    """Two fingertip plates of a parallel gripper, moved kinematically."""

    plate_width: float = 0.02  # m, along the plate, across the closing axis
    plate_height: float = 0.02  # m, vertical; a grasp's z is the plates' vertical centre
    plate_thickness: float = 0.004  # m, along the closing axis (collision uses at least 2 grid cells, grown outward)
    open_width: float = 0.08  # m, fingertip distance when fully open (a Franka hand opens to 8 cm)
    close_speed: float = 0.25  # m/s, each plate, while closing and opening
    descend_speed: float = 0.2  # m/s, while descending onto clay (only where clay is under the open plates)
    hold_time: float = 0.01  # s, closed at distance d
    release_distance: float = 0.005  # m, each plate opens this far before the plates are lifted away
    settle_time: float = 0.03  # s, the clay relaxes after the plates are gone
    friction: float = 0.5  # Coulomb coefficient, fingertip on clay
    clearance: float = 0.0  # m, the plates' lower edge must be at least this high above the table
    press_speed: float = 0.1  # m/s, the closed pads while pressing down (and lifting off)
    contact_offset_cells: float = 0.5  # grid cells the collision faces sit inside the plates' inner faces:
    # grid-based contact lets particles sink about half a cell into a boundary, this cancels it


@dataclass
class WorldConfig:
    """Everything the simulated clay world needs. The domain is a cube over the workspace, z from 0."""

    name: str = "custom"  # preset name, recorded with every result
    material: MaterialConfig = field(default_factory=MaterialConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    grid_n: int = 32  # grid nodes per axis
    domain_size: float = 0.16  # m, edge of the simulated cube: x, y in [-L/2, L/2], z in [0, L)
    boundary_cells: int = 3  # padding cells at each wall; the table (z = 0) is at node index boundary_cells
    dt: float = 4.0e-4  # s, one MPM substep
    gravity: float = 9.81  # m/s^2, along -z
    table_friction: float = 0.6  # Coulomb coefficient, table on clay
    damping: float = 20.0  # 1/s, grid velocity damping (clay is strongly dissipative)
    particles_per_ball: int = 128  # particles sampled in each 1.5 cm ball
    max_balls: int = 125  # capacity (the 5 x 5 x 5 placement grid)
    drop_gap: float = 0.0005  # m, a ball starts this far above what it will rest on
    settle_time: float = 0.03  # s, simulated after a ball is released
    # m, std of each ball's horizontal landing offset from its cell centre (a robot's or a hand's placing
    # error; 0: exactly on the centre). Offsets are drawn from the world's seeded ball stream, cut at 2 std.
    placement_error: float = 0.0
    substeps_per_launch: int = 100  # MPM substeps per kernel launch; divergence (NaN, escape) is checked after each
    arch: str = "cpu"  # Taichi arch: cpu, cuda, vulkan, metal, gpu (the kernel is serial: a GPU gains nothing yet)

    @property
    def dx(self) -> float:
        """Grid spacing, m."""
        return self.domain_size / self.grid_n

    @property
    def origin(self) -> tuple[float, float, float]:
        """World position of grid node (0, 0, 0), m: the table z = 0 is node index ``boundary_cells``."""
        half = self.domain_size / 2
        return (-half, -half, -self.boundary_cells * self.dx)

    @property
    def particle_volume(self) -> float:
        """Rest volume of one particle, m^3 (a 1.5 cm ball shared by ``particles_per_ball``)."""
        return (4.0 / 3.0) * math.pi * 0.0075 ** 3 / self.particles_per_ball

    @property
    def particle_spacing(self) -> float:
        """The rest spacing of the particles, m: the edge of the cube of one particle's volume."""
        return float(self.particle_volume) ** (1.0 / 3.0)

    def validate(self, source: str = "world config") -> "WorldConfig":
        """Raise InputError naming the field when a value cannot run (bad mapping, unstable step, ...)."""
        m = self.material
        if m.return_mapping not in RETURN_MAPPINGS:
            raise InputError(f"return_mapping must be one of {', '.join(RETURN_MAPPINGS)}", file=source,
                             field="material.return_mapping", value=m.return_mapping)
        for name, v in (("material.youngs_modulus", m.youngs_modulus), ("material.density", m.density),
                        ("material.yield_stress", m.yield_stress), ("dt", self.dt), ("domain_size", self.domain_size),
                        ("gripper.close_speed", self.gripper.close_speed),
                        ("gripper.descend_speed", self.gripper.descend_speed),
                        ("gripper.press_speed", self.gripper.press_speed)):
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise InputError("must be a positive number", file=source, field=name, value=v)
        if not 0 <= m.poisson_ratio < 0.5:
            raise InputError("must be in [0, 0.5)", file=source, field="material.poisson_ratio", value=m.poisson_ratio)
        if not (isinstance(self.grid_n, int) and 8 <= self.grid_n <= 512):
            raise InputError("must be an integer in 8..512", file=source, field="grid_n", value=self.grid_n)
        if not (isinstance(self.placement_error, (int, float)) and 0 <= self.placement_error <= 0.005):
            raise InputError("must be in [0, 0.005] m (a third of a cell)", file=source, field="placement_error",
                             value=self.placement_error)
        if self.particles_per_ball < 8:
            raise InputError("must be 8 or more", file=source, field="particles_per_ball", value=self.particles_per_ball)
        cfl = self.dt * m.wave_speed() / self.dx
        if cfl > 0.6:
            raise InputError(f"time step too large for stability: dt * wave speed / dx = {cfl:.2f} (want <= 0.6)",
                             file=source, field="dt", value=self.dt)
        if self.gripper.open_width > self.domain_size:
            raise InputError("open width exceeds the domain", file=source, field="gripper.open_width",
                             value=self.gripper.open_width)
        return self

    def to_dict(self) -> dict:
        return to_dict(self)


def preset_names() -> list[str]:
    """Names of the presets in ``presets/``."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


def load_preset(name: str, overrides: dict | None = None) -> WorldConfig:
    """Load preset ``name`` (ci, default, fine, ...) with optional dotted-key overrides; unknown -> InputError."""
    path = PRESET_DIR / f"{name}.json"
    if not path.is_file():
        raise InputError(f"unknown world preset '{name}'. Available: {', '.join(preset_names())}", field="preset")
    cfg = load_json_config(WorldConfig, path)
    cfg = merge(cfg, overrides)
    return cfg.validate(source=str(path))


def config_from_dict(data: dict, source: str = "world config") -> WorldConfig:
    """A WorldConfig from a plain dict (e.g. a trial.json's config), locked keys."""
    return from_dict(WorldConfig, data, source=source).validate(source=source)
