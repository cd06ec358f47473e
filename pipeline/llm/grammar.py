"""Schemas for grammar-constrained servers: a reply schema bounded so that llama.cpp can compile it."""

from __future__ import annotations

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
