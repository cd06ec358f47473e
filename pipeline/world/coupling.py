"""When two bodies of simulated clay are one piece: the drag test.

MPM has no contact surface between bodies: particles of two bodies that share grid nodes are moved
by the same grid velocities, so clay closer than about one grid cell to other clay moves with it
whether or not their particles ever touched. Which gap that is depends on the grid and the particle
spacing of the preset, so it is measured, not assumed: two balls rest on the table side by side
with a gap between them; one is dragged away from the other at constant speed; the share of its
displacement that the other follows is the drag coupling at that gap (1 = one body, 0 = apart).
``coupling_link`` is the particle gap at which the coupling falls to one half: pieces of clay
closer than it move more with each other than apart, and ``pipeline.geometry.pieces`` counts them
as one piece. ``sculpt world coupling`` prints the sweep: at `ci` (5 mm cells) 92% at a 4.9 mm particle
gap, 73% at 6.0 mm, 23% at 7.2 mm, 2% at 8.4 mm (an X's diagonal balls as placed), link 6.6 mm; at
`default` (3.3 mm cells) 90% at 2.6 mm, 41% at 3.4 mm, 10% at 4.2 mm, link 3.2 mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .balls import BALL_RADIUS, sample_ball
from .config import WorldConfig

DRAG_SPEED = 0.1  # m/s, the dragged ball's speed, away from the other
DRAG_TIME = 0.04  # s of dragging (4 mm at DRAG_SPEED)
SETTLE_TIME = 0.03  # s, both balls settle on the table before the drag
HALF = 0.5  # the coupling at which two bodies stop counting as one piece


@dataclass(frozen=True)
class Drag:
    """One drag test: the balls' centre distance and the particle gap after settling (m), and the share of
    the dragged ball's displacement that the other followed."""

    centre_distance: float
    gap: float
    share: float


def drag_test(cfg: WorldConfig, centre_distance: float, seed: int = 0) -> Drag:
    """Two balls of ``cfg``'s particles ``centre_distance`` m apart on the table; the first is dragged away
    from the second along x for DRAG_TIME (its particles held at DRAG_SPEED, every substep)."""
    from scipy.spatial import cKDTree

    from . import gripper
    from .mpm import MPMSolver

    rng = np.random.default_rng(seed)
    n = cfg.particles_per_ball
    half = np.array([centre_distance / 2, 0.0, BALL_RADIUS], np.float32)
    a = sample_ball(rng, n) + half * np.array([-1, 0, 1], np.float32)
    b = sample_ball(rng, n) + half * np.array([1, 0, 1], np.float32)
    solver = MPMSolver(cfg, 2 * n)
    solver.add_particles(a)
    solver.add_particles(b)
    settle = gripper.settle_phase(cfg, SETTLE_TIME)
    solver.set_plates(settle.plates)
    solver.run(settle.substeps)
    x = solver.positions()
    gap = float(cKDTree(x[:n]).query(x[n:])[0].min())
    a0, b0 = float(x[:n, 0].mean()), float(x[n:, 0].mean())
    for _ in range(max(1, round(DRAG_TIME / cfg.dt))):
        state = solver.state()
        state["v"][:n] = (-DRAG_SPEED, 0.0, 0.0)
        solver.set_state(state)
        solver.run(1)
    x = solver.positions()
    moved_a, moved_b = a0 - float(x[:n, 0].mean()), b0 - float(x[n:, 0].mean())
    return Drag(float(centre_distance), gap, float(moved_b / moved_a) if moved_a > 0 else 0.0)


def drag_sweep(cfg: WorldConfig, steps: int = 9) -> list[Drag]:
    """Drag tests from touching balls (centres one ball apart) to 2 grid cells of gap between their surfaces."""
    lo = 2 * BALL_RADIUS
    return [drag_test(cfg, c) for c in np.linspace(lo, lo + 2 * cfg.dx, steps)]


def link_from_sweep(drags: list[Drag], share: float = HALF) -> float:
    """The particle gap (m) at which the coupling of ``drags`` first falls to ``share``, interpolated
    linearly between the two tests around it; the largest gap tested if it never does."""
    ds = sorted(drags, key=lambda d: d.gap)
    for lo, hi in zip(ds, ds[1:]):
        if lo.share >= share > hi.share:
            return float(lo.gap + (lo.share - share) / (lo.share - hi.share) * (hi.gap - lo.gap))
    if ds and ds[0].share < share:
        return float(ds[0].gap)
    return float(ds[-1].gap) if ds else 0.0


@lru_cache(maxsize=8)
def _sweep(config_json: str) -> tuple[Drag, ...]:
    import json

    from .config import config_from_dict

    return tuple(drag_sweep(config_from_dict(json.loads(config_json))))


def coupling_sweep(cfg: WorldConfig) -> list[Drag]:
    """``drag_sweep`` of ``cfg``, measured once per world configuration in a process (about 5 s at `ci`)."""
    import json
    from dataclasses import asdict

    return list(_sweep(json.dumps(asdict(cfg), sort_keys=True)))


def coupling_link(cfg: WorldConfig) -> float:
    """The particle gap (m) below which two bodies of clay in ``cfg``'s world move as one piece (module
    docstring): where ``coupling_sweep``'s drag coupling falls to HALF."""
    return link_from_sweep(coupling_sweep(cfg))
