"""What every trial does at each step: act, observe, perceive, render, write the step folder."""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from pipeline.trial import TrialWriter
from pipeline.world.actions import execute, recorded

from .config import TrialConfig


STAGE_OF_KIND = {"place": "placement", "grasp": "grasps", "press": "presses"}  # timing stage per action kind


@dataclass
class Timings:
    """Wall seconds per stage of a trial (planning, placement, grasps, perception, rendering, ...)."""

    seconds: dict = field(default_factory=dict)

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


@dataclass
class Observation:
    """One observation of the world: the capture and its perception."""

    points: np.ndarray  # (N, 3) float32 metres, the fused capture
    colors: np.ndarray  # (N, 3) float32 in [0, 1]
    perceived: object  # pipeline.perception.Perceived


class StepRecorder:
    """Executes actions on a world and writes one step folder per action (DESIGN.md trial directory)."""

    def __init__(self, world, writer: TrialWriter | None, cfg: TrialConfig, timings: Timings):
        self.world, self.writer, self.cfg, self.timings = world, writer, cfg, timings
        self.last: Observation | None = None

    def observe(self) -> Observation:
        """Capture and perceive the clay; perception starts from the last step's clusters."""
        from pipeline.perception import perceive

        with self.timings.stage("perception"):
            cap = self.world.observe()
            previous = self.last.perceived if self.last is not None else None
            per = perceive(cap, seed=self.cfg.seed, previous=previous)
        self.last = Observation(cap.points, cap.colors, per)
        return self.last

    def act(self, action: dict) -> None:
        """Execute a 'place' ({'cell'}), 'grasp' ({'grasp': {x, y, z, rz, d}}) or 'press'
        ({'press': {x, y, z, rz}}) action on the world (pipeline.world.actions)."""
        with self.timings.stage(STAGE_OF_KIND.get(action.get("kind"), "actions")):
            execute(self.world, action)

    def step(self, index: int, action: dict, **extra) -> Observation:
        """Act, observe, render and write steps/<index>/; returns the new observation."""
        self.act(action)
        obs = self.observe()
        with self.timings.stage("rendering"):
            images = self.world.render(self.cfg.render_cameras, px=self.cfg.step_px)
        record = dict(action)
        world_record = getattr(self.world, "last_action", None)
        if world_record is not None:
            record["world"] = world_record
        record.update(extra)
        with self.timings.stage("writing"):
            self.writer.write_step(index, action=record, cloud=obs.points, colors=obs.colors,
                                   clusters=obs.perceived.to_npz_dict(), images=images)
        return obs

    def replay(self, action: dict) -> Observation:
        """Re-execute a recorded action without writing (resume): same world state, same random streams."""
        self.act(action)
        return self.observe()

    def finish(self) -> None:
        """Write final/: the last capture and the views CLIP scores and raters see (kept if already complete:
        a trial killed between final/ and its status is resumed to here)."""
        from pipeline.trial import layout

        if (self.writer.root / layout.FINAL_DIR / layout.DONE_MARK).exists():
            return
        obs = self.last if self.last is not None else self.observe()
        images = {}
        with self.timings.stage("rendering"):
            for px in self.cfg.final_px:
                images.update(self.world.render(self.cfg.render_cameras, px=int(px)))
        self.writer.write_final(cloud=obs.points, colors=obs.colors, images=images)


def recorded_actions(root) -> list[dict]:
    """The actions ({'kind', 'cell' | 'grasp' | 'press'}) of the finished steps of the trial folder
    ``root``, in order (for resuming, or replaying the trial in a fresh world)."""
    from pipeline.trial import TrialReader

    return [recorded(s.action) for s in TrialReader(root).steps()]
