"""The soft segment planner: Algorithm 1 of the paper.

    if gamma(p) = False:                 # the assistance role says it needs help with the shape
        s0, OS = occupancy of zeta(p)    # the prior's cells (supported ones, bottom-up)
    while theta(s_t) = False:            # the termination role
        if iter % 2 == 0: add sigma(p, s_t)      # the planner role
        else:             remove phi(p, s_t)     # the removal role
        iter += 1

Every reply goes through ``pipeline.planner.grid``: cells outside the grid, unsupported,
unreachable, repeated or not placed are dropped with their reason, so the ordered placement list
is always gravity-valid. A failed reply (after the backend's retries) changes nothing and is
recorded; a failed termination reply counts as "not done"; a failed assistance reply counts as
"needs help". ``max_iterations`` ends runaway loops.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any, Callable

from pipeline.common.errors import InputError
from pipeline.llm.base import LLMBackend, LLMReply
from pipeline.roles.requests import assistance_request, planner_request, removal_request, termination_request

from .grid import Cell, gravity_valid, parse_cells, plan_additions, plan_removals


@dataclass
class PlannerConfig:
    max_iterations: int = 20  # add/remove iterations before the planner stops regardless of termination
    prior: str = "templates"  # shape prior (pipeline.prior registry) for zeta(p)
    seed: int = 0  # seed passed to the prior
    show_prior: bool = True  # put the prior's cells in the planner/removal prompts when gamma(p) = False
    nearest: bool = False  # accept the prior's nearest template where its match is below the threshold


def _reply_summary(reply: LLMReply) -> dict:
    why = reply.value.get("reason") if isinstance(reply.value, dict) else None
    return {"ok": reply.ok, "attempts": reply.attempts, "reason": reply.reason,
            "answer_reason": why[:500] if isinstance(why, str) else None}


def _field(reply: LLMReply, key: str) -> Any:
    return reply.value.get(key) if reply.ok and isinstance(reply.value, dict) else None


def plan(prompt: str, backend: LLMBackend, config: PlannerConfig | None = None,
         log: Callable[[dict], None] | None = None) -> dict:
    """Run Algorithm 1 for ``prompt`` with ``backend`` answering every role.

    Returns plan.json's dict: {"prompt", "cells": [[i, j, k], ...] in placement order,
    "iterations": [one record per role call], "prior": {...}, "llm": {...}, "config": {...},
    "stopped": why the loop ended, "seconds"}.
    """
    from pipeline.prior import check_prompt, shape_prior

    cfg = config or PlannerConfig()
    if not isinstance(prompt, str) or not prompt.strip():
        raise InputError("the shape prompt is empty", field="prompt", value=prompt)
    if int(cfg.max_iterations) < 0:
        raise InputError("max_iterations must be 0 or more", field="max_iterations", value=cfg.max_iterations)
    t0 = time.perf_counter()

    def emit(record: dict) -> None:
        if log is not None:
            try:
                log({"type": "planner", **record})
            except Exception:
                pass

    order: list[Cell] = []
    iterations: list[dict] = []
    history: list[dict] = []
    # a reasoner that is not an LLM plans from the prior alone: a prompt the prior refuses stops here
    match = None if backend.is_llm else check_prompt(prompt, cfg.prior, cfg.nearest)

    # gamma(p): does the reasoner need help?
    reply = backend.ask(assistance_request(prompt), log=log)
    need = _field(reply, "need_help")
    need_help = need if isinstance(need, bool) else True
    rec = {"iteration": None, "role": "assistance", "need_help": need_help, "gamma": not need_help,
           **_reply_summary(reply)}
    if not isinstance(need, bool):
        rec["no_answer"] = "no valid answer: counted as needing help (the prior is used)"
    iterations.append(rec)
    emit(rec)

    if need_help and match is None:  # the LLM asks for the prior's shape: it must have one for the prompt
        match = check_prompt(prompt, cfg.prior, cfg.nearest)
    prior = shape_prior(prompt, name=cfg.prior, seed=cfg.seed)
    prior_cells = prior.cells() if need_help else None
    if need_help:
        added, dropped = plan_additions([tuple(c) for c in prior.cells()], order)
        order.extend(added)
        rec = {"iteration": None, "role": "prior", "action": "initialise", "applied": [list(c) for c in added],
               "dropped": dropped}
        iterations.append(rec)
        emit(rec)

    stopped = "iteration cap"
    t = 0
    while True:
        treply = backend.ask(termination_request(prompt, order, t, history), log=log)
        done = _field(treply, "done") is True
        rec = {"iteration": t, "role": "termination", "done": done, **_reply_summary(treply)}
        iterations.append(rec)
        emit(rec)
        if done:
            stopped = "termination"
            break
        if t >= cfg.max_iterations:
            break
        shown = prior_cells if cfg.show_prior else None
        if t % 2 == 0:
            reply = backend.ask(planner_request(prompt, order, t, shown), log=log)
            cells, dropped = parse_cells(_field(reply, "add"))
            applied, more = plan_additions(cells, order)
            order.extend(applied)
            action, role = "add", "planner"
        else:
            reply = backend.ask(removal_request(prompt, order, t, shown), log=log)
            cells, dropped = parse_cells(_field(reply, "remove"))
            applied, more = plan_removals(cells, order)
            gone = set(applied)
            order = [c for c in order if c not in gone]
            action, role = "remove", "removal"
        rec = {"iteration": t, "role": role, "action": action, "proposed": len(cells),
               "applied": [list(c) for c in applied], "dropped": dropped + more, **_reply_summary(reply)}
        iterations.append(rec)
        history.append({"iteration": t, "action": action, "applied": rec["applied"]})
        emit(rec)
        t += 1

    cells_out = [list(c) for c in order]
    assert gravity_valid(cells_out), "planner produced an invalid order"  # grid.py guarantees it
    result = {
        "prompt": prompt,
        "cells": cells_out,
        "iterations": iterations,
        "prior": {**prior.describe(), "used": bool(need_help), "match": match},
        "llm": backend.describe(),
        "config": asdict(cfg),
        "stopped": stopped,
        "seconds": round(time.perf_counter() - t0, 4),
    }
    emit({"iteration": t, "role": "result", "cells": len(cells_out), "stopped": stopped})
    return result


def occupancy_iou(cells_a, cells_b) -> float:
    """IoU of two cell sets (1.0 when both are empty)."""
    a = {tuple(map(int, c)) for c in cells_a}
    b = {tuple(map(int, c)) for c in cells_b}
    if not a and not b:
        return 1.0
    return len(a & b) / len(a | b)
