"""SimWorld: the simulated clay world (MLS-MPM on Taichi) behind the ClayWorld interface.

>>> world = SimWorld("ci", seed=0)
>>> world.place_ball((2, 2, 0)); world.grasp(Grasp(0.0, 0.0, 0.01, 0.0, 0.01))
>>> world.press(Press(0.0, 0.0, 0.006, 0.0))
>>> world.particles().shape   # (P, 3) float32, metres
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng

from . import gripper
from .balls import BALL_RADIUS, drop_height, sample_ball
from .base import Capture, ClayWorld, Grasp, Press, cell_center, check_cell
from .config import WorldConfig, load_preset
from .mpm import N_PL, MPMSolver, SimulationDiverged

__all__ = ["SimWorld", "SimulationDiverged"]


class SimWorld(ClayWorld):
    """Clay balls on a table and a two-plate parallel gripper, simulated with MLS-MPM.

    ``config`` is a WorldConfig or a preset name ('ci', 'default', 'fine'); ``seed`` fixes the particle
    sampling and the camera noise, and with it the whole run (the simulation itself is deterministic).
    """

    can_press = True
    replayable = True  # deterministic: re-executing the recorded actions rebuilds the state

    def __init__(self, config: WorldConfig | str = "default", seed: int = 0):
        self.config = load_preset(config) if isinstance(config, str) else config.validate()
        self.seed = int(seed)
        self._ball_rng = make_rng(self.seed, "world", "balls")
        cfg = self.config
        self.solver = MPMSolver(cfg, capacity=cfg.max_balls * cfg.particles_per_ball)
        self.balls: list[dict] = []  # one record per placed ball: cell, drop centre, rest centre
        self.history: list[dict] = []  # one record per action: kind, substeps, seconds, details
        self.last_action: dict | None = None

    # --- state ----------------------------------------------------------------------------------
    def particles(self) -> np.ndarray:
        """(P, 3) float32 copy of the clay's particle positions, metres."""
        return self.solver.positions().copy()

    def volume(self) -> float:
        """Clay volume, m^3: sum over particles of J (current / rest volume) times the rest volume."""
        return float(self.solver.state()["J"].astype(np.float64).sum() * self.config.particle_volume)

    def rest_volume(self) -> float:
        """Volume of the clay as placed, m^3 (particles times their rest volume)."""
        return self.solver.n * self.config.particle_volume

    def snapshot(self) -> dict:
        """A copy of the full simulation state (particles, time, the actions made), for ``restore``."""
        return {"state": self.solver.state(), "time": self.solver.time, "balls": list(self.balls),
                "history": len(self.history)}

    def restore(self, snap: dict) -> None:
        """Return to a state from ``snapshot``: the actions tried since are forgotten too, so an observation
        after a search on copies of the state (the oracle's) draws the noise a replay of the trial draws."""
        self.solver.set_state(snap["state"])
        self.solver.time = snap["time"]
        self.balls = list(snap["balls"])
        del self.history[snap["history"]:]

    @property
    def substeps_run(self) -> int:
        """MPM substeps simulated so far."""
        return self.solver.substeps_run

    def _run(self, phase: gripper.Phase) -> None:
        self.solver.set_plates(phase.plates)
        self.solver.run(phase.substeps)

    # --- ClayWorld ------------------------------------------------------------------------------
    def place_ball(self, cell) -> None:
        """Drop a 1.5 cm ball above cell (i, j, k): it is released just above whatever lies under the cell's
        centre (clay, else the table), off the centre by ``config.placement_error`` (std, m), and falls
        and settles for ``config.settle_time`` seconds."""
        cell = check_cell(cell)
        cfg = self.config
        if len(self.balls) >= cfg.max_balls:
            raise InputError(f"the world holds at most {cfg.max_balls} balls", field="cell", value=list(cell))
        t0 = time.perf_counter()
        centre = np.asarray(cell_center(cell), dtype=np.float64)
        if cfg.placement_error > 0:  # drawn only when set, so exact placement keeps its random stream
            err = cfg.placement_error
            centre[:2] += np.clip(self._ball_rng.normal(0.0, err, size=2), -2 * err, 2 * err)
        z = drop_height(self.particles(), centre[:2], radius=BALL_RADIUS, gap=cfg.drop_gap)
        drop = np.array([centre[0], centre[1], z])
        pts = sample_ball(self._ball_rng, cfg.particles_per_ball) + drop.astype(np.float32)
        first = self.solver.n
        self.solver.add_particles(pts)
        phase = gripper.settle_phase(cfg, cfg.settle_time)
        before = self.substeps_run
        self._run(phase)
        rest = self.solver.positions()[first:].mean(0)
        record = {"kind": "place", "cell": list(cell), "drop_centre": drop.round(5).tolist(),
                  "rest_centre": rest.round(5).tolist(), "substeps": self.substeps_run - before,
                  "seconds": round(time.perf_counter() - t0, 4)}
        self.balls.append(record)
        self.history.append(record)
        self.last_action = record

    def grasp(self, action: Grasp) -> None:
        """Execute a grasp: descend open onto (x, y, z) rotated by rz, close to d, hold, open, retreat.

        Refused with InputError, before any simulation step, when outside ACTION_BOUNDS or when a plate's
        lower edge would be below the table. Raises SimulationDiverged if the simulation blows up.
        """
        cfg = self.config
        action = gripper.validate_grasp(action, cfg)
        t0 = time.perf_counter()
        before = self.substeps_run
        phases: list[str] = []
        half_gap = gripper.approach_half_gap(action, cfg, self.particles())
        descend = gripper.descend_phase(action, cfg, self.particles(), half_gap)
        if descend is not None:
            self._run(descend)
            phases.append(descend.name)
        close = gripper.close_phase(action, cfg, self.particles(), half_gap)
        if close is not None:
            for phase in [close, *gripper.release_phases(action, cfg)]:
                self._run(phase)
                phases.append(phase.name)
        if phases:
            self._run(gripper.settle_phase(cfg, cfg.gripper.settle_time))
            phases.append("settle")
        self.solver.set_plates(np.zeros(N_PL, dtype=np.float32))  # plates lifted away
        record = {"kind": "grasp", "grasp": action.to_dict(), "phases": phases,
                  "contact": close is not None, "substeps": self.substeps_run - before,
                  "seconds": round(time.perf_counter() - t0, 4)}
        self.history.append(record)
        self.last_action = record

    def press(self, action: Press) -> None:
        """Execute a press: the closed pads descend at (x, y) turned by rz until their lower face is at z,
        hold, lift, and the clay settles. Refused with InputError, before any simulation step, when outside
        PRESS_BOUNDS. No clay under the pad above z: nothing is simulated (contact False)."""
        cfg = self.config
        action = gripper.validate_press(action, cfg)
        t0 = time.perf_counter()
        before = self.substeps_run
        phases = gripper.press_phases(action, cfg, self.particles())
        for phase in phases:
            self._run(phase)
        names = [phase.name for phase in phases]
        if phases:
            self._run(gripper.settle_phase(cfg, cfg.gripper.settle_time))
            names.append("settle")
        self.solver.set_plates(np.zeros(N_PL, dtype=np.float32))
        record = {"kind": "press", "press": action.to_dict(), "phases": names, "contact": bool(phases),
                  "substeps": self.substeps_run - before, "seconds": round(time.perf_counter() - t0, 4)}
        self.history.append(record)
        self.last_action = record

    def observe(self) -> Capture:
        """A fused, noisy RGB-D capture of clay, table and background from the four virtual cameras.

        The camera noise is drawn from a stream named by the seed and the number of actions done so far,
        so a trial replayed to the same point (a resumed one) sees the same capture."""
        from .observe import capture

        return capture(self.particles(), make_rng(self.seed, "world", "observe", len(self.history)))

    def render(self, cameras: Sequence[str] = ("top", "iso"), px: int = 224) -> dict:
        """Rendered views of the clay surface: {(camera, px): (px, px, 3) uint8}."""
        from .render import render_views

        return render_views(self.particles(), cameras=tuple(cameras), px=px)
