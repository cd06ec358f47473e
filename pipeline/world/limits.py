"""A world's grasp limits and the clamp that keeps a predicted grasp inside them.

Kept with the world (not the action model) so the trial runner and the oracle use them without
loading torch.
"""

from __future__ import annotations

from .base import Grasp


def world_limits(world) -> dict:
    """The world's grasp limits: {'z_min': lowest safe z, 'd_max': open width} (metres); a world without
    a clay-world config (a robot) gets {'z_min': 0, 'd_max': None}."""
    try:
        from .gripper import min_grasp_z

        return {"z_min": float(min_grasp_z(world.config)), "d_max": float(world.config.gripper.open_width)}
    except (ImportError, AttributeError):
        return {"z_min": 0.0, "d_max": None}


def clamp_grasp(grasp: Grasp, limits: dict) -> tuple[Grasp, bool]:
    """The grasp with z raised to limits['z_min'] and d kept below limits['d_max']; and whether it changed."""
    z = max(grasp.z, limits.get("z_min") or 0.0)
    d = grasp.d if not limits.get("d_max") else min(grasp.d, 0.999 * limits["d_max"])
    out = Grasp(grasp.x, grasp.y, z, grasp.rz, d)
    return out, (z != grasp.z or d != grasp.d)
