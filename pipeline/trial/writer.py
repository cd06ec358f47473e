"""Writes a trial directory as the trial goes; nothing finished is ever rewritten (DESIGN.md)."""

from __future__ import annotations

import shutil
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pipeline.common.errors import InputError
from pipeline.common.io import append_jsonl, read_json, write_json, write_ply
from pipeline.common.versions import package_versions

from . import layout


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def save_png(path: Path, image: np.ndarray) -> None:
    """Save an (H, W, 3) or (H, W, 4) uint8 image as PNG, atomically."""
    from PIL import Image

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must be (H, W, 3|4) uint8, got {img.shape} {img.dtype}")
    tmp = path.with_name(f".{path.name}.tmp")
    Image.fromarray(img).save(tmp, format="PNG")
    tmp.replace(path)


class TrialWriter:
    """Append-only writer of one trial directory. Use ``create`` for a new trial, ``resume`` to go on."""

    def __init__(self, root: Path):
        self.root = Path(root)

    # --- opening ------------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        root: str | Path,
        *,
        prompt: str,
        seed: int,
        config: Mapping[str, Any],
        source: str = "pipeline",
        shape: str | None = None,
        backends: Mapping[str, str] | None = None,
        command: list[str] | None = None,
    ) -> "TrialWriter":
        """Start a new trial in ``root`` (created; must not already hold a trial)."""
        root = Path(root)
        if (root / layout.TRIAL_JSON).exists():
            raise InputError("already holds a trial; pass --resume to continue it or choose another --out",
                             file=str(root))
        root.mkdir(parents=True, exist_ok=True)
        (root / layout.STEPS_DIR).mkdir(exist_ok=True)
        meta = {
            "prompt": prompt,
            "shape": shape if shape is not None else prompt,
            "seed": int(seed),
            "source": source,
            "status": "running",
            "reason": None,
            "backends": dict(backends or {}),
            "config": dict(config),
            "versions": package_versions(),
            "command": command if command is not None else sys.argv,
            "created_at": _now(),
            "updated_at": _now(),
            "timings": {},
        }
        write_json(root / layout.TRIAL_JSON, meta)
        w = cls(root)
        w.event("trial_started", prompt=prompt, seed=int(seed), source=source)
        return w

    @classmethod
    def resume(cls, root: str | Path) -> "TrialWriter":
        """Reopen an existing trial to continue it; steps cut short by a kill are removed."""
        root = Path(root)
        if not (root / layout.TRIAL_JSON).exists():
            raise InputError("holds no trial.json to resume", file=str(root))
        w = cls(root)
        for d in sorted((root / layout.STEPS_DIR).glob("[0-9]" * 4)):
            if not (d / layout.DONE_MARK).exists():
                shutil.rmtree(d)
        w.event("trial_resumed", completed_steps=len(w.completed_steps()))
        meta = w.meta()
        if meta.get("status") != "running":
            w._update_meta(status="running", reason=None)
        return w

    # --- metadata ----------------------------------------------------------------------------
    def meta(self) -> dict:
        return read_json(self.root / layout.TRIAL_JSON)

    def _update_meta(self, **fields) -> None:
        meta = self.meta()
        meta.update(fields)
        meta["updated_at"] = _now()
        write_json(self.root / layout.TRIAL_JSON, meta)

    def set_status(self, status: str, *, reason: str | None = None, timings: Mapping[str, float] | None = None) -> None:
        """Set trial.json's status ('running', 'done' or 'failed') with an optional reason and timings."""
        if status not in layout.STATUSES:
            raise ValueError(f"status must be one of {layout.STATUSES}, got {status!r}")
        fields: dict[str, Any] = {"status": status, "reason": reason}
        if timings is not None:
            fields["timings"] = {k: round(float(v), 4) for k, v in timings.items()}
        self._update_meta(**fields)
        self.event("status", status=status, reason=reason)

    # --- events ------------------------------------------------------------------------------
    def event(self, kind: str, **data: Any) -> None:
        """Append one line to events.jsonl: a decision, an action, an LLM call (prompt and reply), an error."""
        append_jsonl(self.root / layout.EVENTS, {"t": _now(), "time": time.time(), "kind": kind, **data})

    # --- plan ----------------------------------------------------------------------------------
    def write_plan(self, plan: Mapping[str, Any]) -> None:
        """Write plan.json once: {"prompt", "cells": [[i, j, k], ...] in placement order, "iterations", "prior"}."""
        path = self.root / layout.PLAN_JSON
        if path.exists():
            raise InputError("plan.json is already written; a trial's plan is never rewritten", file=str(path))
        if "cells" not in plan:
            raise ValueError("a plan needs 'cells'")
        write_json(path, dict(plan))
        self.event("plan", cells=len(plan["cells"]))

    # --- goal ----------------------------------------------------------------------------------
    def write_goal(self, cloud: np.ndarray, made: Mapping[str, Any]) -> None:
        """Write goal.ply once (the goal cloud, (N, 3) float32 metres) and record it in trial.json as
        ``"goal": "goal.ply"`` with ``"goal_made"`` (how it was made)."""
        if self.meta().get("goal"):
            raise InputError("the goal is already written; a trial's goal is never rewritten",
                             file=str(self.root / layout.GOAL_PLY))
        path = self.root / layout.GOAL_PLY
        tmp = path.with_name(f".{path.name}.tmp")
        write_ply(tmp, np.asarray(cloud, dtype=np.float32))
        tmp.replace(path)
        self._update_meta(goal=layout.GOAL_PLY, goal_made=dict(made))
        self.event("goal", goal=layout.GOAL_PLY, made={k: v for k, v in made.items() if k != "params"})

    # --- steps ---------------------------------------------------------------------------------
    def completed_steps(self) -> list[int]:
        """Indices of steps whose folder was written completely."""
        return sorted(int(d.name) for d in (self.root / layout.STEPS_DIR).glob("[0-9]" * 4)
                      if (d / layout.DONE_MARK).exists())

    def write_step(
        self,
        index: int,
        *,
        action: Mapping[str, Any],
        cloud: np.ndarray,
        colors: np.ndarray | None = None,
        clusters: Mapping[str, np.ndarray] | None = None,
        images: Mapping[tuple[str, int], np.ndarray] | None = None,
    ) -> Path:
        """Write steps/<index>/: cloud.ply, clusters.npz, action.json, view_<camera>_<px>.png; marked complete last.

        cloud: (N, 3) float32 metres; colors: (N, 3) in [0, 1]; images: {(camera, px): (H, W, 3) uint8}.
        """
        d = self.root / layout.STEPS_DIR / layout.step_name(index)
        if (d / layout.DONE_MARK).exists():
            raise InputError(f"step {index} is already complete; finished steps are never rewritten", file=str(d))
        if d.exists():
            shutil.rmtree(d)
        tmp = d.with_name(f".{d.name}.partial")
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        write_ply(tmp / layout.CLOUD_PLY, cloud, colors)
        if clusters:
            np.savez_compressed(tmp / layout.CLUSTERS_NPZ, **{k: np.asarray(v) for k, v in clusters.items()})
        write_json(tmp / layout.ACTION_JSON, {"step": index, **dict(action)})
        for (camera, px), img in (images or {}).items():
            save_png(tmp / layout.image_name(camera, px), img)
        (tmp / layout.DONE_MARK).write_text(_now() + "\n")
        tmp.rename(d)
        self.event("step", step=index, action=dict(action))
        return d

    def write_final(
        self,
        *,
        cloud: np.ndarray,
        colors: np.ndarray | None = None,
        images: Mapping[tuple[str, int], np.ndarray] | None = None,
    ) -> Path:
        """Write final/: cloud.ply and the views CLIP scores and raters see."""
        d = self.root / layout.FINAL_DIR
        if (d / layout.DONE_MARK).exists():
            raise InputError("final/ is already complete", file=str(d))
        d.mkdir(exist_ok=True)
        write_ply(d / layout.CLOUD_PLY, cloud, colors)
        for (camera, px), img in (images or {}).items():
            save_png(d / layout.image_name(camera, px), img)
        (d / layout.DONE_MARK).write_text(_now() + "\n")
        self.event("final", images=sorted(layout.image_name(c, p) for c, p in (images or {})))
        return d
