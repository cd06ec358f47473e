"""What a trial wrote that its seed decides, for comparing an interrupted and resumed trial with one that ran
through: every file's bytes or JSON, less wall times, the writer's lock and the LLM cache."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pipeline.common.io import read_json


class Killed(BaseException):
    """Stands for SIGKILL: not an Exception, so the runner records nothing (as after a real kill)."""


def untimed(obj):
    """A JSON value without its wall-time fields ('seconds'), the one thing a seed does not fix."""
    if isinstance(obj, dict):
        return {k: untimed(v) for k, v in obj.items() if k != "seconds"}
    if isinstance(obj, list):
        return [untimed(v) for v in obj]
    return obj


def trial_digest(trial: Path) -> dict:
    """{relative path: JSON text or sha256} of everything a trial wrote that its seed decides: clouds,
    clusters, actions, plan, images; not trial.json, events.jsonl, the LLM cache or the writer's lock."""
    out = {}
    for p in sorted(Path(trial).rglob("*")):
        rel = p.relative_to(trial).as_posix()
        if not p.is_file() or p.name in (".complete", ".lock") or rel.startswith(("trial.json", "events.jsonl",
                                                                                  "llm_cache")):
            continue
        if p.suffix == ".json":
            out[rel] = json.dumps(untimed(read_json(p)), sort_keys=True)
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out
