"""The parallel gripper: validating a 5D grasp or a press and turning it into timed motions of two
fingertip plates.

A grasp (x, y, z, rz, d) puts the fingertip midpoint at (x, y, z): the plates' vertical centre is z,
the closing axis is (cos rz, sin rz, 0), and the plates' inner faces close to a distance d. Motion:
descend open above (x, y, z), close to d, hold, open, retreat. Free-space motion is not simulated
(it moves no clay): the plates start just clear of the clay, and once open they are lifted away.

A press (x, y, z, rz) uses the same two plates with the fingers closed: together they are one pad,
two plate thicknesses along the closing axis (at least three grid cells) by the plate width across it.
Motion: descend from just above the highest clay under the pad until the pad's lower face is at z,
hold, lift by ``release_distance``; then the pad is lifted away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.common.errors import InputError

from . import mpm as K
from .base import Grasp, Press
from .config import WorldConfig


@dataclass
class Phase:
    """One motion of the plates: ``plates`` is the (N_PL,) vector at the phase's start, run for ``substeps``."""

    name: str  # descend, close, hold, open, settle
    plates: np.ndarray
    substeps: int
    half_gap: float  # m, half the fingertip distance at the phase's start


def plate_half_extents(cfg: WorldConfig) -> tuple[float, float, float]:
    """Collision half extents (along the closing axis, across, vertical), m. A plate thinner than two grid
    cells is thickened outward (its inner face stays put) so that it always covers grid nodes."""
    g = cfg.gripper
    thickness = max(g.plate_thickness, 2.0 * cfg.dx)
    return thickness / 2, g.plate_width / 2, g.plate_height / 2


def min_grasp_z(cfg: WorldConfig) -> float:
    """Lowest grasp z (m) whose plates stay above the table: half the plate height plus the clearance."""
    return cfg.gripper.plate_height / 2 + cfg.gripper.clearance


def validate_grasp(grasp: Grasp, cfg: WorldConfig) -> Grasp:
    """Raise InputError (naming the field) for a grasp outside ACTION_BOUNDS, or whose plates would go below
    the table, or whose distance d is not less than the open width. Returns the grasp."""
    if not isinstance(grasp, Grasp):
        raise InputError("a grasp is a Grasp(x, y, z, rz, d)", field="grasp", value=grasp)
    grasp.validate()
    zmin = min_grasp_z(cfg)
    if grasp.z < zmin - 1e-9:
        raise InputError(f"grasp z={grasp.z:.4f} puts the fingertip plates' lower edge "
                         f"{grasp.z - cfg.gripper.plate_height / 2:.4f} m below the table; z must be >= {zmin:.4f}",
                         field="z")
    if grasp.d >= cfg.gripper.open_width:
        raise InputError(f"grasp d={grasp.d:.4f} is not less than the open width {cfg.gripper.open_width:.4f}",
                         field="d")
    return grasp


def _axes(rz: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([math.cos(rz), math.sin(rz), 0.0]), np.array([-math.sin(rz), math.cos(rz), 0.0])


def plate_vector(grasp: Grasp, cfg: WorldConfig, half_gap: float, *, z: float | None = None,
                 close_speed: float = 0.0, vz: float = 0.0) -> np.ndarray:
    """The kernel's (N_PL,) plate vector: inner faces at +-half_gap from the grasp centre (height ``z``,
    default grasp.z), each plate moving toward the centre at ``close_speed`` m/s (negative opens) and up at vz."""
    ax, _ = _axes(grasp.rz)
    ha, hb, hz = plate_half_extents(cfg)
    centre = np.array([grasp.x, grasp.y, grasp.z if z is None else z])
    out = np.zeros(K.N_PL, dtype=np.float64)
    out[K.PL_ACTIVE] = 1.0
    out[K.PL_COS], out[K.PL_SIN] = ax[0], ax[1]
    out[K.PL_HA], out[K.PL_HB], out[K.PL_HZ] = ha, hb, hz
    out[K.PL_MU] = cfg.gripper.friction
    face = half_gap - cfg.gripper.contact_offset_cells * cfg.dx  # collision face, see contact_offset_cells
    for sigma, c, v in ((-1.0, K.PL_C0, K.PL_V0), (1.0, K.PL_C1, K.PL_V1)):
        out[c:c + 3] = centre + sigma * (face + ha) * ax
        out[v:v + 3] = -sigma * close_speed * ax + np.array([0.0, 0.0, vz])
    return out.astype(np.float32)


def _local(particles: np.ndarray, grasp: Grasp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ax, bx = _axes(grasp.rz)
    q = np.asarray(particles, dtype=np.float64) - np.array([grasp.x, grasp.y, grasp.z])
    return q @ ax, q @ bx, q[:, 2]


def _steps(distance: float, speed: float, dt: float) -> tuple[int, float]:
    """Substeps to travel ``distance`` at about ``speed``, and the exact speed that arrives on the last one."""
    n = max(1, math.ceil(distance / (speed * dt)))
    return n, distance / (n * dt)


def approach_half_gap(grasp: Grasp, cfg: WorldConfig, particles: np.ndarray) -> float:
    """Half opening (m) the plates descend with: just clear of all clay in the column they pass through
    on the way down to z, at most ``open_width / 2`` (wider clay is landed on), at least d / 2."""
    ha, hb, hz = plate_half_extents(cfg)
    margin = 1.5 * cfg.dx
    s_open = cfg.gripper.open_width / 2
    if not len(particles):
        return s_open
    qa, qb, qz = _local(particles, grasp)
    column = (np.abs(qb) < hb + margin) & (qz > -hz - margin) & (np.abs(qa) < s_open)
    if not column.any():
        return s_open
    return max(grasp.d / 2, min(s_open, float(np.abs(qa[column]).max()) + margin))


def descend_phase(grasp: Grasp, cfg: WorldConfig, particles: np.ndarray, half_gap: float) -> Phase | None:
    """Lowering the plates, open to ``half_gap``, onto z: simulated only from just above the highest clay
    under their footprint; None when nothing is under it (free-space motion moves no clay)."""
    ha, hb, hz = plate_half_extents(cfg)
    margin = 0.5 * cfg.dx
    if not len(particles):
        return None
    qa, qb, qz = _local(particles, grasp)
    face = half_gap - cfg.gripper.contact_offset_cells * cfg.dx
    under = ((np.abs(qa) > face - margin) & (np.abs(qa) < face + 2 * ha + margin)
             & (np.abs(qb) < hb + margin) & (qz > -hz - margin))
    if not under.any():
        return None
    z_start = grasp.z + float(qz[under].max()) + hz + margin  # lower edge just above the highest clay
    n, speed = _steps(z_start - grasp.z, cfg.gripper.descend_speed, cfg.dt)
    return Phase("descend", plate_vector(grasp, cfg, half_gap, z=z_start, vz=-speed), n, half_gap)


def close_phase(grasp: Grasp, cfg: WorldConfig, particles: np.ndarray, half_gap: float) -> Phase | None:
    """Closing from ``half_gap`` to d/2 each; the free part of the way, until just outside the clay between
    the plates (the slab they sweep), is skipped. None if no clay is between the plates."""
    target = grasp.d / 2
    if not len(particles):
        return None
    qa, qb, qz = _local(particles, grasp)
    ha, hb, hz = plate_half_extents(cfg)
    margin = 1.5 * cfg.dx
    between = (np.abs(qb) < hb + margin) & (np.abs(qz) < hz + margin) & (np.abs(qa) < half_gap)
    if not between.any():
        return None
    start = min(half_gap, float(np.abs(qa[between]).max()) + margin)
    if start <= target:
        return None
    n, speed = _steps(start - target, cfg.gripper.close_speed, cfg.dt)
    return Phase("close", plate_vector(grasp, cfg, start, close_speed=speed), n, start)


def release_phases(grasp: Grasp, cfg: WorldConfig) -> list[Phase]:
    """Hold closed at d, then open by ``release_distance``; the plates are then clear and lifted away."""
    g = cfg.gripper
    target = grasp.d / 2
    hold = Phase("hold", plate_vector(grasp, cfg, target), max(1, round(g.hold_time / cfg.dt)), target)
    n, speed = _steps(g.release_distance, g.close_speed, cfg.dt)
    opening = Phase("open", plate_vector(grasp, cfg, target, close_speed=-speed), n, target)
    return [hold, opening]


def settle_phase(cfg: WorldConfig, seconds: float) -> Phase:
    """No plates: the clay relaxes for ``seconds``."""
    return Phase("settle", np.zeros(K.N_PL, dtype=np.float32), max(1, round(seconds / cfg.dt)), 0.0)


# --- the press: both plates, fingers closed, as one pad ---------------------------------------------

def pad_half_extents(cfg: WorldConfig) -> tuple[float, float, float]:
    """Collision half extents of the closed pads (along the closing axis, across, vertical), m: two plate
    thicknesses along the closing axis, at least three grid cells (with two, a clay layer thinner than a
    cell slips between the pad's nodes: at `ci` a 10 mm pad pressed to 7 mm left the clay at 11 mm)."""
    g = cfg.gripper
    return max(2.0 * g.plate_thickness, 3.0 * cfg.dx) / 2, g.plate_width / 2, g.plate_height / 2


def validate_press(press: Press, cfg: WorldConfig) -> Press:
    """Raise InputError (naming the field) for a press outside PRESS_BOUNDS; returns the press."""
    if not isinstance(press, Press):
        raise InputError("a press is a Press(x, y, z, rz)", field="press", value=press)
    return press.validate()


def pad_vector(press: Press, cfg: WorldConfig, face_z: float, *, vz: float = 0.0) -> np.ndarray:
    """The kernel's (N_PL,) plate vector for the closed pads with their lower face at ``face_z`` moving up at
    ``vz`` m/s. Both plates are the same box (a box applied twice leaves a velocity as once). Its collision
    face sits ``contact_offset_cells`` below the pad's face, as a grasp's sits inside the fingertips."""
    ax, _ = _axes(press.rz)
    ha, hb, hz = pad_half_extents(cfg)
    lower = face_z - cfg.gripper.contact_offset_cells * cfg.dx
    centre = np.array([press.x, press.y, lower + hz])
    out = np.zeros(K.N_PL, dtype=np.float64)
    out[K.PL_ACTIVE] = 1.0
    out[K.PL_COS], out[K.PL_SIN] = ax[0], ax[1]
    out[K.PL_HA], out[K.PL_HB], out[K.PL_HZ] = ha, hb, hz
    out[K.PL_MU] = cfg.gripper.friction
    for c, v in ((K.PL_C0, K.PL_V0), (K.PL_C1, K.PL_V1)):
        out[c:c + 3] = centre
        out[v:v + 3] = (0.0, 0.0, vz)
    return out.astype(np.float32)


def under_pad(press: Press, cfg: WorldConfig, particles: np.ndarray, margin: float) -> np.ndarray:
    """(P,) bool: the particles inside the pad's footprint grown by ``margin`` (any height)."""
    ha, hb, _ = pad_half_extents(cfg)
    ax, bx = _axes(press.rz)
    q = np.asarray(particles, dtype=np.float64)[:, :2] - np.array([press.x, press.y])
    return (np.abs(q @ ax[:2]) < ha + margin) & (np.abs(q @ bx[:2]) < hb + margin)


def press_phases(press: Press, cfg: WorldConfig, particles: np.ndarray) -> list[Phase]:
    """Descend (from just above the highest clay under the pad down to z), hold, lift; [] when no clay under
    the pad reaches above z (the stroke would touch nothing)."""
    g = cfg.gripper
    if not len(particles):
        return []
    margin = 0.5 * cfg.dx
    under = under_pad(press, cfg, particles, margin)
    if not under.any():
        return []
    top = float(np.asarray(particles)[under, 2].max())
    if top <= press.z:
        return []
    start = top + margin + g.contact_offset_cells * cfg.dx
    n, speed = _steps(start - press.z, g.press_speed, cfg.dt)
    descend = Phase("descend", pad_vector(press, cfg, start, vz=-speed), n, 0.0)
    hold = Phase("hold", pad_vector(press, cfg, press.z), max(1, round(g.hold_time / cfg.dt)), 0.0)
    n, speed = _steps(g.release_distance, g.press_speed, cfg.dt)
    lift = Phase("lift", pad_vector(press, cfg, press.z, vz=speed), n, 0.0)
    return [descend, hold, lift]
