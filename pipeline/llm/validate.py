"""Reply validation: the request's JSON schema (jsonschema) plus semantic checks per role."""

from __future__ import annotations

import math
from typing import Callable

import jsonschema

from pipeline.world.base import GRID_CELLS

MAX_ERRORS = 5  # errors reported back to the model per attempt


def _schema_errors(obj, schema: dict) -> list[str]:
    try:
        validator = jsonschema.Draft202012Validator(schema)
        errs = sorted(validator.iter_errors(obj), key=lambda e: list(e.absolute_path))
    except RecursionError:
        return ["reply JSON is nested too deeply"]
    out = []
    for e in errs[:MAX_ERRORS]:
        where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        msg = e.message if len(e.message) < 300 else e.message[:300] + "..."
        out.append(f"at {where}: {msg}")
    return out


def _cells_in_grid(obj: dict, key: str) -> list[str]:
    out = []
    for n, c in enumerate(obj.get(key) or []):
        if not (isinstance(c, list) and len(c) == 3):
            continue
        for v in c:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v != int(v) or not 0 <= v < GRID_CELLS:
                out.append(f"at {key}/{n}: cell {c} is not three integers in 0..{GRID_CELLS - 1}")
                break
    return out[:MAX_ERRORS]


def _check_planner(obj: dict) -> list[str]:
    return _cells_in_grid(obj, "add")


def _check_removal(obj: dict) -> list[str]:
    return _cells_in_grid(obj, "remove")


def _check_subgoal(obj: dict) -> list[str]:
    out = []
    mods = obj.get("modifications") or []
    if not obj.get("done") and not mods:
        out.append("'done' is false but 'modifications' is empty: give at least one modification or set done true")
    for n, m in enumerate(mods):
        d = m.get("direction")
        if isinstance(d, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in d):
            if not all(math.isfinite(v) for v in d) or not any(abs(v) > 1e-9 for v in d):
                out.append(f"at modifications/{n}/direction: {d} must be a finite, non-zero vector")
    return out[:MAX_ERRORS]


SEMANTIC_CHECKS: dict[str, Callable[[dict], list[str]]] = {
    "planner": _check_planner,
    "removal": _check_removal,
    "subgoal": _check_subgoal,
}


def validate_reply(role: str, obj, schema: dict) -> list[str]:
    """Errors of ``obj`` against ``schema`` and the role's semantic checks; [] when valid."""
    errors = _schema_errors(obj, schema)
    if errors:
        return errors
    check = SEMANTIC_CHECKS.get(role)
    return check(obj) if check else []
