"""Fuzz: a thousand malformed or hostile replies never raise out of the planner and never yield an
out-of-grid or unsupported cell (both through ask()'s validation and straight past it)."""

from __future__ import annotations

import json

import numpy as np

from pipeline.llm.base import LLMBackend, LLMReply
from scripted_backend import ScriptedBackend
from pipeline.planner import PlannerConfig, gravity_valid, plan

KEYS = {"assistance": "need_help", "planner": "add", "removal": "remove", "termination": "done"}
PROMPTS = ["X", "line", "a tall line", "pyramid", "chair", "airplane"]


def junk(rng: np.random.Generator, depth: int = 0):
    """A random JSON-able value: numbers (huge ones too), strings, bools, None, lists, dicts."""
    r = rng.integers(0, 10 if depth < 4 else 6)
    if r == 0:
        return int(rng.integers(-10, 10))
    if r == 1:
        return float(rng.choice([1e308, -1e308, 10.0 ** 30, 0.5, -0.0, 3.0]))
    if r == 2:
        return int(rng.choice([2 ** 63, -(2 ** 70), 10 ** 40]))
    if r == 3:
        return str(rng.choice(["1", "2", "zero", "", "[1,2,0]", "\u0000", "x" * 500]))
    if r == 4:
        return bool(rng.integers(0, 2))
    if r == 5:
        return None
    if r in (6, 7):
        return [junk(rng, depth + 1) for _ in range(int(rng.integers(0, 5)))]
    return {str(rng.choice(["add", "remove", "done", "need_help", "cells", "reason", "x"])): junk(rng, depth + 1)
            for _ in range(int(rng.integers(0, 4)))}


def hostile_value(rng: np.random.Generator, role: str):
    key = KEYS[role]
    r = rng.integers(0, 8)
    if r == 0:
        return junk(rng)
    if r == 1:
        return {key: junk(rng)}
    if r == 2:  # cells, often out of the grid or of the wrong type
        return {key: [[junk(rng) if rng.random() < 0.2 else int(rng.integers(-3, 8)) for _ in range(int(rng.integers(1, 5)))]
                      for _ in range(int(rng.integers(0, 30)))]}
    if r == 3:  # in-grid cells in random order: most unsupported
        return {key: rng.integers(0, 5, size=(int(rng.integers(0, 40)), 3)).tolist()}
    if r == 4:
        return {key: [[10 ** 30, 1e308, -1], [float("nan"), 0, 0], [2.5, 1, 0]]}
    if r == 5:
        return {"wrong": [[1, 1, 0]], "reason": 5}
    if r == 6:
        return {key: bool(rng.integers(0, 2)) if role in ("termination", "assistance") else "all of them"}
    nested = []
    for _ in range(int(rng.integers(1, 60))):
        nested = [nested]
    return {key: nested}


def hostile_text(rng: np.random.Generator, role: str) -> str:
    value = hostile_value(rng, role)
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = str(value)
    r = rng.integers(0, 6)
    if r == 0:
        return f"Here you go:\n```json\n{text}\n```"
    if r == 1:
        return text[: int(rng.integers(0, len(text) + 1))]  # truncated
    if r == 2:
        return "I refuse. " + "{" * int(rng.integers(1, 50))
    if r == 3:
        return "[" * 5000 + "]" * 5000
    return text


def plan_until(backend, calls: int, *, max_iterations: int) -> None:
    """Plan the prompts in turn until ``backend`` has answered ``calls`` requests; every plan must hold
    gravity-valid integer cells in the grid and serialise as strict JSON."""
    n = 0
    while backend.calls < calls:
        p = plan(PROMPTS[n % len(PROMPTS)], backend, PlannerConfig(max_iterations=max_iterations))
        n += 1
        assert gravity_valid(p["cells"])
        assert all(isinstance(v, int) and 0 <= v <= 4 for c in p["cells"] for v in c)
        json.dumps(p, allow_nan=False)


def test_thousand_hostile_texts_through_ask():
    rng = np.random.default_rng(1234)
    backend = ScriptedBackend(lambda req, msgs: hostile_text(rng, req.role), max_retries=1)
    plan_until(backend, 1000, max_iterations=6)
    assert backend.calls >= 1000


class Unvalidated(LLMBackend):
    """Hands hostile values straight to the planner as if they were valid replies."""

    name = "unvalidated"

    def __init__(self, seed: int):
        super().__init__("fuzz")
        self.rng = np.random.default_rng(seed)

    def ask(self, request, log=None):
        self.calls += 1
        value = hostile_value(self.rng, request.role)
        return LLMReply(ok=True, value=value if isinstance(value, dict) else {"v": value}, raw=[], attempts=1)


def test_thousand_hostile_values_past_validation():
    backend = Unvalidated(seed=99)
    plan_until(backend, 1000, max_iterations=8)
