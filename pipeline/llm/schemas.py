"""JSON schemas of the reply of every role (what the prompts in pipeline/prompts/ ask for)."""

from __future__ import annotations

from pipeline.world.base import GRID_CELLS

from .validate import SUBGOAL_FUNCTIONS

_INDEX = {"type": "integer", "minimum": 0, "maximum": GRID_CELLS - 1}
CELL = {"type": "array", "items": _INDEX, "minItems": 3, "maxItems": 3}
CELLS = {"type": "array", "items": CELL, "maxItems": GRID_CELLS ** 3}
REASON = {"type": "string", "maxLength": 2000}

ASSISTANCE = {
    "type": "object",
    "properties": {"need_help": {"type": "boolean"}, "reason": REASON},
    "required": ["need_help"],
}
PLANNER = {
    "type": "object",
    "properties": {"add": CELLS, "reason": REASON},
    "required": ["add"],
}
REMOVAL = {
    "type": "object",
    "properties": {"remove": CELLS, "reason": REASON},
    "required": ["remove"],
}
TERMINATION = {
    "type": "object",
    "properties": {"done": {"type": "boolean"}, "reason": REASON},
    "required": ["done"],
}
MODIFICATION = {
    "type": "object",
    "properties": {
        "cluster": {"type": "integer", "minimum": 0, "maximum": 9},
        "function": {"type": "string", "enum": list(SUBGOAL_FUNCTIONS)},
        "direction": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        "weight": {"type": "number", "minimum": 0, "maximum": 1},
    },
    "required": ["cluster", "function", "direction", "weight"],
}
SUBGOAL = {
    "type": "object",
    "properties": {
        "done": {"type": "boolean"},
        "modifications": {"type": "array", "items": MODIFICATION, "maxItems": 10},
        "reason": REASON,
    },
    "required": ["done", "modifications"],
}
RATING = {
    "type": "object",
    "properties": {"rating": {"type": "integer", "minimum": 1, "maximum": 5}, "reason": REASON},
    "required": ["rating", "reason"],
}

SCHEMAS = {"assistance": ASSISTANCE, "planner": PLANNER, "removal": REMOVAL, "termination": TERMINATION,
           "subgoal": SUBGOAL, "rating": RATING}


GRAMMAR_MAX_BOUND = 16  # longest list a grammar-constrained server is allowed to produce
GRAMMAR_NUMBER_STEP = 0.1  # a bounded number becomes an enum of values this far apart (weights: 0, 0.1, ..., 1)


def grammar_schema(schema: dict) -> dict:
    """A copy of ``schema`` for servers that compile it into a sampling grammar (llama.cpp):
    ``maxLength`` is dropped and ``maxItems`` capped at GRAMMAR_MAX_BOUND (llama.cpp unrolls each unit
    into a nested rule and fails on large bounds), and a small integer range becomes an ``enum``, a
    small number range an ``enum`` of GRAMMAR_NUMBER_STEP steps (llama-cpp-python's converter ignores
    minimum/maximum; SmolLM2 answered weights of 2.5 and 8). Replies are still validated against the
    full schema."""
    if isinstance(schema, list):
        return [grammar_schema(v) for v in schema]
    if not isinstance(schema, dict):
        return schema
    out = {}
    for k, v in schema.items():
        if k == "maxLength":
            continue
        if k == "maxItems" and isinstance(v, int):
            out[k] = min(v, GRAMMAR_MAX_BOUND)
            continue
        out[k] = grammar_schema(v)
    lo, hi = out.get("minimum"), out.get("maximum")
    if out.get("type") == "integer" and isinstance(lo, int) and isinstance(hi, int) and 0 <= hi - lo <= GRAMMAR_MAX_BOUND:
        out = {k: v for k, v in out.items() if k not in ("type", "minimum", "maximum")}
        out["enum"] = list(range(lo, hi + 1))
    elif (out.get("type") == "number" and isinstance(lo, (int, float)) and isinstance(hi, (int, float))
          and 0 <= (hi - lo) / GRAMMAR_NUMBER_STEP <= GRAMMAR_MAX_BOUND):
        steps = int(round((hi - lo) / GRAMMAR_NUMBER_STEP))
        out = {k: v for k, v in out.items() if k not in ("type", "minimum", "maximum")}
        out["enum"] = sorted({round(lo + i * (hi - lo) / max(steps, 1), 6) for i in range(steps + 1)})
    return out
