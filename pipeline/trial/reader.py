"""Reads a trial directory (made by the simulator, a robot, or imported captures)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import read_json, read_jsonl, read_ply

from . import layout


@dataclass
class StepRecord:
    """One finished step: its folder, its action.json, and its images keyed by (camera, px)."""

    index: int
    path: Path
    action: dict
    images: dict[tuple[str, int], Path] = field(default_factory=dict)

    def cloud(self) -> tuple[np.ndarray, np.ndarray | None]:
        return read_ply(self.path / layout.CLOUD_PLY)

    def clusters(self) -> dict[str, np.ndarray] | None:
        p = self.path / layout.CLUSTERS_NPZ
        if not p.exists():
            return None
        with np.load(p) as z:
            return {k: z[k] for k in z.files}


def _images(folder: Path) -> dict[tuple[str, int], Path]:
    out = {}
    for p in sorted(folder.glob("view_*.png")):
        parsed = layout.parse_image_name(p.name)
        if parsed:
            out[parsed] = p
    return out


class TrialReader:
    """Read-only view of one trial directory."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not (self.root / layout.TRIAL_JSON).is_file():
            raise InputError("is not a trial directory (no trial.json)", file=str(self.root))
        self.meta: dict = read_json(self.root / layout.TRIAL_JSON)

    @property
    def prompt(self) -> str:
        return self.meta["prompt"]

    @property
    def shape(self) -> str:
        return self.meta.get("shape") or self.meta["prompt"]

    @property
    def source(self) -> str:
        return self.meta.get("source", "pipeline")

    @property
    def seed(self) -> int:
        return int(self.meta.get("seed", 0))

    @property
    def status(self) -> str:
        return self.meta.get("status", "unknown")

    def plan(self) -> dict | None:
        p = self.root / layout.PLAN_JSON
        return read_json(p) if p.exists() else None

    def events(self) -> list[dict]:
        return read_jsonl(self.root / layout.EVENTS)

    def steps(self) -> list[StepRecord]:
        """Finished steps in order (folders cut short by a kill are skipped)."""
        out = []
        for d in sorted((self.root / layout.STEPS_DIR).glob("[0-9]" * 4)):
            if not (d / layout.DONE_MARK).exists():
                continue
            out.append(StepRecord(int(d.name), d, read_json(d / layout.ACTION_JSON), _images(d)))
        return out

    def has_final(self) -> bool:
        return (self.root / layout.FINAL_DIR / layout.CLOUD_PLY).exists()

    def final_images(self) -> dict[tuple[str, int], Path]:
        return _images(self.root / layout.FINAL_DIR)

    def final_cloud(self) -> tuple[np.ndarray, np.ndarray | None]:
        p = self.root / layout.FINAL_DIR / layout.CLOUD_PLY
        if not p.exists():
            raise InputError("trial has no final/cloud.ply", file=str(self.root))
        return read_ply(p)

    def goal_cloud(self) -> np.ndarray | None:
        """The trial's goal cloud (N, 3) float32 metres (goal.ply, as trial.json's "goal" names it), or None."""
        name = self.meta.get("goal")
        if not name:
            return None
        path = (self.root / name).resolve()
        if self.root.resolve() not in path.parents:
            raise InputError("goal must name a file inside the trial", file=str(self.root / layout.TRIAL_JSON),
                             field="goal", value=name)
        return read_ply(path)[0]

    def scores(self) -> dict | None:
        p = self.root / layout.SCORES_JSON
        return read_json(p) if p.exists() else None
