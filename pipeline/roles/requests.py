"""Request builders, one per role: the prompt text (from pipeline/prompts/), the reply schema and
the same facts as a structured ``payload`` for non-LLM reasoners."""

from __future__ import annotations

import json

import numpy as np

from pipeline.llm.base import LLMRequest
from pipeline.prompts import render
from pipeline.roles import schemas


def _cells_text(cells) -> str:
    cells = [list(map(int, c)) for c in cells]
    return json.dumps(cells) if cells else "(none)"


def _cells(cells) -> list[list[int]]:
    return [[int(v) for v in c] for c in cells]


def _prior_note(prior_cells) -> str:
    if prior_cells is None:
        return ""
    return ("A text-to-3D model suggested this occupancy for the shape (a guide, not a rule; "
            f"{len(prior_cells)} cells): {_cells_text(prior_cells)}\n")


def assistance_request(shape: str) -> LLMRequest:
    """Does the reasoner need the prior's occupancy to start from? Reply {"need_help": bool, "reason"}.

    In Algorithm 1's terms gamma(p) = not need_help.
    """
    return LLMRequest("assistance", render("assistance", shape=shape), schemas.ASSISTANCE,
                      {"shape_prompt": shape})


def _cells_request(role: str, schema: dict, shape: str, placed, iteration: int, prior_cells) -> LLMRequest:
    """The planner and removal requests: the same facts (placed cells, iteration, prior), their own prompt."""
    placed = _cells(placed)
    prompt = render(role, shape=shape, iteration=iteration, n_placed=len(placed),
                    placed=_cells_text(placed), prior_note=_prior_note(prior_cells))
    return LLMRequest(role, prompt, schema,
                      {"shape_prompt": shape, "occupancy": placed, "iteration": int(iteration),
                       "prior_cells": None if prior_cells is None else _cells(prior_cells)})


def planner_request(shape: str, placed, iteration: int, prior_cells=None) -> LLMRequest:
    """Cells to add. placed: [[i, j, k], ...] in placement order. Reply {"add": [[i, j, k], ...], "reason"}."""
    return _cells_request("planner", schemas.PLANNER, shape, placed, iteration, prior_cells)


def removal_request(shape: str, placed, iteration: int, prior_cells=None) -> LLMRequest:
    """Placed cells to remove. Reply {"remove": [[i, j, k], ...], "reason"}."""
    return _cells_request("removal", schemas.REMOVAL, shape, placed, iteration, prior_cells)


def termination_request(shape: str, placed, iteration: int, history: list[dict] | None = None) -> LLMRequest:
    """Is the plan done? history: the last iterations' {"action", "applied": [...]}. Reply {"done": bool, "reason"}."""
    placed = _cells(placed)
    history = list(history or [])[-2:]
    hist_text = "; ".join(f"iteration {h.get('iteration')}: {h.get('action')} {len(h.get('applied', []))} cell(s)"
                          for h in history) or "(none yet)"
    prompt = render("termination", shape=shape, iteration=iteration, n_placed=len(placed),
                    placed=_cells_text(placed), history=hist_text)
    return LLMRequest("termination", prompt, schemas.TERMINATION,
                      {"shape_prompt": shape, "occupancy": placed, "iteration": int(iteration),
                       "history": [{"iteration": h.get("iteration"), "action": h.get("action"),
                                    "applied": _cells(h.get("applied", []))} for h in history]})


def _check_clusters(clusters_llm) -> np.ndarray:
    arr = np.asarray(clusters_llm, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1:
        raise ValueError(f"clusters must be (K, P, 3), e.g. (10, 50, 3); got {arr.shape}")
    return arr


def _clusters_text(arr: np.ndarray, units: str, form) -> str:
    from pipeline.roles.forms import cluster_form

    return cluster_form(form).text(arr.astype(np.float32), units=units)


def _units_text(units: str) -> str:
    return {"mm": "in millimetres", "m": "in metres", "cm": "in centimetres"}.get(units, f"in {units}")


def _unavailable_note(unavailable: list[dict]) -> str:
    if not unavailable:
        return ""
    return ("These modifications were proposed for the clay as it is now, but the robot cannot make them "
            f"(choose others, or reply done): {json.dumps(unavailable)}\n")


VOLUME_NOTES = {
    "kept": "Clay keeps its volume: a body lengthened by s becomes 1/sqrt(s) as wide and as tall, a flattened one "
            "wider.",
    "paper": "A modification changes its one axis and leaves the other two.",
}


def subgoal_request(shape: str, clusters_llm, units: str = "mm", unavailable: list[dict] | None = None,
                    form="paper", volume: str = "kept") -> LLMRequest:
    """Modifications for the next sub-goal. clusters_llm: (10, 50, 3) float, metres, ordered bottom first.
    unavailable: modifications ({"cluster", "function", "direction", "weight"}) already proposed for this
    state that the robot could not make (told to the reasoner so that it proposes others).
    form: how the clusters are written (pipeline.roles.forms; "paper" is the paper's 50-point form).
    volume: the form a modification takes when it names none (pipeline.geometry.modify.VOLUME_FORMS; the
    prompt says which, and the rule reasoner proposes in it).

    Reply {"done": bool, "modifications": [{"cluster": int or [int, ...], "function", "direction", "weight"
    [, "volume"]}], "reason"}.
    """
    from pipeline.geometry.groups import describe_groups
    from pipeline.geometry.modify import check_volume, describe_functions

    check_volume(volume)

    arr = _check_clusters(clusters_llm)
    unavailable = [dict(m) for m in unavailable or []]
    prompt = render("subgoal", shape=shape, units=_units_text(units), clusters=_clusters_text(arr, units, form),
                    functions=describe_functions(), unavailable_note=_unavailable_note(unavailable),
                    volume_note=VOLUME_NOTES[volume], groups=describe_groups(arr))
    return LLMRequest("subgoal", prompt, schemas.SUBGOAL, {"shape_prompt": shape, "clusters": arr.tolist(),
                                                           "unavailable": unavailable, "volume": volume})


def rating_request(shape: str, clusters_llm: np.ndarray, units: str = "mm", form="paper") -> LLMRequest:
    """How well does the clay match ``shape``? clusters_llm: (10, 50, 3) float, metres, ordered bottom first.
    form: how the clusters are written (pipeline.roles.forms).

    Reply {"rating": int 1..5, "reason": str}.
    """
    arr = _check_clusters(clusters_llm)
    prompt = render("rating", shape=shape, units=_units_text(units), clusters=_clusters_text(arr, units, form))
    return LLMRequest("rating", prompt, schemas.RATING, {"shape_prompt": shape, "clusters": arr.tolist()})


REQUEST_BUILDERS = {"assistance": assistance_request, "planner": planner_request, "removal": removal_request,
                    "termination": termination_request, "subgoal": subgoal_request, "rating": rating_request}
