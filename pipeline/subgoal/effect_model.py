"""The pipeline's effect model: an action tried on a simulated copy of the clay as perceived, before the
robot makes it (model-predictive action selection, as RoboCook and RoboCraft plan with a learned dynamics
model; here the model is the clay simulator itself, rebuilt from perception).

At each refinement step the perceived clay (the cameras' points, never the world's particles) is filled
into a solid with the clay's known volume (pipeline.perception.fill: the robot knows how much clay it
placed), the solid becomes the particles of a model world (a SimWorld of the model's preset, at rest,
settled under gravity), and each candidate action for the sub-goal is simulated on a copy of it. A
candidate is scored by the Chamfer distance from a target surface to the model clay's visible surface
(``visible_surface``), before and after; the pipeline's target is the prior's shape aligned to the clay
(what the rule reasoner's sub-goals aim at: a sub-goal cloud itself keeps x and y where a press spreads
the clay, so every press scored worse than doing nothing against it). The pipeline executes the best
candidate, or none where none is predicted closer by MIN_GAIN: the modification is then unavailable
and the reasoner is asked for another.

A robot plugs in the same way: its perception gives the points; the model is a simulator preset
calibrated to its clay (``TrialConfig.effect_model`` on: the trial's preset; off: the geometric grasp
check alone).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# A candidate must bring the model's clay closer to the target by this share of the distance. Tried at `ci`,
# seed 0 (BENCHMARKS.md `## shapes`): with the rule reasoner's 0.5% margin instead of its 2%, 0.2% let flower
# and pyramid make 11 and 21 actions and end 3-4% closer (5 of 8 improved); 1% with the 0.5% margin kept
# them (6%, 10%) but refused the line's second press and the column's first layer squeeze (6 of 8, median
# 6.6%); 0.2% with the 2% margin: 6 of 8, median 7.1%.
MIN_GAIN = 0.002
# The same for the 'solid' target (EffectModel.score_solid). Measured on 54 pipeline actions of the eight shapes at
# `ci` (replayed; BENCHMARKS.md `## shapes`): actions predicted closer by less than 0.03 mm (about 0.75% of the
# distances there) truly changed the distance by +0.001 mm on average (half of them closer), the rest by -0.13 mm
# (94% closer): below this the prediction is noise.
MIN_GAIN_SOLID = 0.0075
SURFACE_VOXEL_SHARE = 1.0  # surface voxels: this many particle spacings


@dataclass
class Scored:
    """One candidate's prediction: distances (m) of the sub-goal to the model clay's surface before and
    after the action."""

    before: float
    after: float

    @property
    def gain(self) -> float:
        return 1.0 - self.after / self.before if self.before > 0 else 0.0

    def to_dict(self) -> dict:
        return {"before_mm": round(self.before * 1000, 3), "after_mm": round(self.after * 1000, 3),
                "gain_pct": round(100 * self.gain, 2)}


def visible_surface(particles: np.ndarray, spacing: float) -> np.ndarray:
    """The particles (M, 3) m on the clay's outer surface: those in occupied voxels (``spacing`` wide,
    occupancy closed by one voxel) with an empty face neighbour other than the table below."""
    from scipy import ndimage

    p = np.asarray(particles, np.float64)
    vox = spacing * SURFACE_VOXEL_SHARE
    lo = p.min(0) - 2 * vox
    idx = np.floor((p - lo) / vox).astype(int)
    occ = np.zeros(idx.max(0) + 3, bool)
    occ[tuple(idx.T)] = True
    solid = ndimage.binary_closing(occ, structure=ndimage.generate_binary_structure(3, 1), border_value=0) | occ
    solid = ndimage.binary_fill_holes(solid)
    outside = ~solid
    touches = np.zeros_like(solid)
    for axis in range(3):
        for shift in (1, -1):
            if axis == 2 and shift == 1:  # the voxel below (np.roll by +1 brings it here): the table
                continue
            touches |= np.roll(outside, shift, axis=axis)
    surf = solid & touches
    keep = surf[tuple(idx.T)]
    return p[keep] if keep.any() else p


def made_candidate(predictions) -> dict | None:
    """Of a step's recorded predictions (``action.json``'s ``effect_model``: a list of ``Scored.to_dict()`` with
    ``chosen_by``), the candidate the model chose: the one predicted closest; None where the model did not judge
    the step (no list: it was not used, or was unavailable)."""
    if not isinstance(predictions, list) or not predictions:
        return None
    return min(predictions, key=lambda p: p["after_mm"])


class EffectModel:
    """A simulated copy of the perceived clay on which candidate actions are tried (module docstring).

    ``config``: the model world's WorldConfig; ``n_particles``: the clay's particles (balls placed times
    particles per ball); ``seed``: the fill's sampling."""

    def __init__(self, config, n_particles: int, seed: int = 0):
        from pipeline.world.sim import SimWorld

        self.config = config
        self.n = int(n_particles)
        self.seed = int(seed)
        self.world = SimWorld(config, seed=seed)
        self.spacing = config.particle_spacing
        self._snap = None
        self._surface = None
        self.filled_share: float | None = None
        self.loaded_step: int | None = None  # the refinement iteration whose perceived clay is loaded

    @property
    def volume(self) -> float:
        return self.n * float(self.config.particle_volume)

    def load(self, clay: np.ndarray, step: int = 0) -> bool:
        """Rebuild the model's clay from the perceived points ``clay`` (M, 3) m; False when the perceived
        shell does not hold the clay's volume (pipeline.perception.fill), and the model is then unavailable."""
        from pipeline.common.seeding import make_rng
        from pipeline.perception.fill import solid_points
        from pipeline.world import gripper

        self.loaded_step = step
        solid, share = solid_points(clay, self.volume, self.n, make_rng(self.seed, "effect-model", step))
        self.filled_share = share
        if solid is None:
            self._snap = None
            return False
        n = len(solid.points)
        self.world.solver.set_state({"x": solid.points, "v": np.zeros((n, 3), np.float32),
                                     "C": np.zeros((n, 3, 3), np.float32),
                                     "B": np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)),
                                     "J": np.ones(n, np.float32)})
        self.world._run(gripper.settle_phase(self.config, self.config.settle_time))
        self._snap = self.world.snapshot()
        self._surface = visible_surface(self._snap["state"]["x"], self.spacing)  # the same for every candidate
        return True

    @property
    def ready(self) -> bool:
        return self._snap is not None

    def predict(self, action) -> np.ndarray:
        """The model's particles (n, 3) m after ``action`` (a Grasp or a Press, or a list of them made in order:
        a squeeze and the press after it) from the loaded state."""
        from pipeline.world.base import Press

        try:  # the world is at the loaded state: load leaves it there, and every prediction returns it there
            for a in (action if isinstance(action, (list, tuple)) else [action]):
                if isinstance(a, Press):
                    self.world.press(a)
                else:
                    self.world.grasp(a)
            return self.world.particles()
        finally:
            self.world.restore(self._snap)

    @property
    def particles(self) -> np.ndarray:
        """The model's clay (n, 3) m as loaded (filled from perception and settled)."""
        if self._snap is None:
            raise RuntimeError("the effect model has no clay loaded")
        return np.asarray(self._snap["state"]["x"], np.float64)

    def score_solid(self, action, target: np.ndarray) -> Scored:
        """How close ``action`` brings the model's clay to ``target`` (N, 3) m, a solid cloud (the prior's shape
        with the clay's volume, aligned to the model's clay): Chamfer distance between it and all the model's
        particles, before and after; the model holds the clay's whole volume, which the cameras cannot see."""
        from pipeline.geometry.distances import chamfer

        target = np.asarray(target, np.float64).reshape(-1, 3)
        return Scored(chamfer(target, self.particles), chamfer(target, np.asarray(self.predict(action), np.float64)))

    def score(self, action, target: np.ndarray) -> Scored:
        """How close ``action`` brings the model's clay to ``target`` (N, 3) m, a visible surface (the prior's
        shape aligned to the clay): Chamfer distance to the model clay's visible surface before and after."""
        from pipeline.geometry.distances import chamfer

        target = np.asarray(target, np.float64).reshape(-1, 3)
        before = chamfer(target, self._surface)
        after = chamfer(target, visible_surface(self.predict(action), self.spacing))
        return Scored(before, after)
