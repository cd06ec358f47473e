"""JSON schemas of the reply of every role (what the prompts in pipeline/prompts/ ask for)."""

from __future__ import annotations

from pipeline.geometry.modify import VOLUME_FORMS
from pipeline.world.base import GRID_CELLS

SUBGOAL_FUNCTIONS = ("lengthen", "shorten", "flatten", "thin")  # the sub-goal functions a modification names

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
_CLUSTER = {"type": "integer", "minimum": 0}
MODIFICATION = {
    "type": "object",
    "properties": {
        # one cluster (0..9), or a list of them modified as one body (a layer, a bar, the whole shape); a cluster
        # that does not exist or an empty list passes here and is refused by the modification API with its
        # reason (pipeline.geometry.modify.Modification.validate): the others of the reply are made, and the
        # reasoner is told on its next ask
        "cluster": {"anyOf": [_CLUSTER, {"type": "array", "items": _CLUSTER, "maxItems": 10}]},
        "function": {"type": "string", "enum": list(SUBGOAL_FUNCTIONS)},
        "direction": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
        "weight": {"type": "number", "minimum": 0, "maximum": 1},
        "volume": {"type": "string", "enum": list(VOLUME_FORMS)},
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
