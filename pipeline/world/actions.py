"""Actions as a trial records them (action.json, DESIGN.md 'Actions') and their execution on a world.

A record is ``{"kind": "place", "cell": [i, j, k]}``, ``{"kind": "grasp", "grasp": {x, y, z, rz, d}}``
or ``{"kind": "press", "press": {x, y, z, rz}}``; every other key of an action.json (what the world
reported, why the sculptor chose it) is ignored here.
"""

from __future__ import annotations

from pipeline.common.errors import InputError

from .base import ACTION_KEYS, ACTION_KINDS, PRESS_KEYS, ClayWorld, Grasp, Press, check_cell

Action = Grasp | Press


def record_of(action: Action) -> dict:
    """The record of a grasp or a press: {"kind", "grasp" | "press": {...}}."""
    if isinstance(action, Grasp):
        return {"kind": "grasp", "grasp": action.to_dict()}
    if isinstance(action, Press):
        return {"kind": "press", "press": action.to_dict()}
    raise TypeError(f"an action is a Grasp or a Press, got {type(action).__name__}")


def _params(record: dict, kind: str, keys: tuple[str, ...], where: str | None) -> dict:
    values = record.get(kind)
    if not isinstance(values, dict) or set(values) != set(keys):
        raise InputError(f"a {kind} action needs '{kind}' with exactly {', '.join(keys)}", file=where,
                         field=kind, value=values)
    return {k: float(values[k]) for k in keys}


def from_record(record: dict, where: str | None = None):
    """The cell (i, j, k), Grasp or Press of a record; InputError naming the file and field otherwise."""
    kind = record.get("kind") if isinstance(record, dict) else None
    if kind not in ACTION_KINDS:
        raise InputError(f"unknown action kind. Valid: {', '.join(ACTION_KINDS)}", file=where, field="kind",
                         value=kind)
    if kind == "place":
        return check_cell(record.get("cell"))
    if kind == "grasp":
        return Grasp(**_params(record, "grasp", ACTION_KEYS, where))
    return Press(**_params(record, "press", PRESS_KEYS, where))


def execute(world: ClayWorld, record: dict, where: str | None = None) -> None:
    """Execute a recorded action on ``world`` (place_ball, grasp or press)."""
    what = from_record(record, where)
    if record["kind"] == "place":
        world.place_ball(what)
    elif record["kind"] == "grasp":
        world.grasp(what)
    else:
        world.press(what)


def recorded(record: dict) -> dict:
    """Only the keys that say what was done: {"kind", and "cell" | "grasp" | "press"}."""
    return {k: record[k] for k in ("kind", "cell", "grasp", "press") if k in record}
