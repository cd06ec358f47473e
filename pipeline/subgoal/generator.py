"""The sub-goal generator (LLM-Based Sub-Goal Generation): prompt + the 10 ordered clusters -> the
modifications to apply and the sub-goal cloud they make.

The reasoner sees the 50-point view of each cluster (the farthest-point prefix of the 256 points,
as perception stores it); the chosen modifications are applied, in order, to the 256-point clusters.
A modification names one cluster or a list of them (a layer, a bar, the whole shape: their union is
modified as one body) and takes the volume-kept form unless it names the paper's (``SubgoalConfig.volume``
is the default). A modification that fails validation (pipeline.geometry.modify.Modification: a cluster
that does not exist, an empty list, a weight outside 0..1) is dropped with its reason; a 'done' answer ends
refinement (any modifications sent with it are ignored and listed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from pipeline.common.io import short_json
from pipeline.common.errors import InputError
from pipeline.geometry.modify import Modification, apply_modification
from pipeline.llm.base import LLMBackend
from pipeline.roles.forms import ask_fitted
from pipeline.roles.requests import subgoal_request


@dataclass
class SubgoalConfig:
    llm_points: int = 50  # points per cluster in the text the reasoner sees
    max_modifications: int = 5  # modifications applied from one reply; the rest are dropped
    units: str = "mm"  # units of the coordinates in the prompt
    reply_tokens: int = 512  # context kept free for the reply when the clusters' text form is fitted to it
    # the form of a modification whose reply names none (pipeline.geometry.modify.VOLUME_FORMS): 'kept' (the
    # clay's volume kept, DESIGN.md "Sub-goals") or 'paper' (the paper's one-axis forms)
    volume: str = "kept"


@dataclass
class SubgoalResult:
    """ok: the reasoner gave a valid reply. done: it says refinement is finished.

    modifications: applied, in order. goal_clusters: (K, P, 3) float32 metres, the sub-goal.
    dropped: [{"modification", "reason"}]. reply: {"ok", "attempts", "reason", "answer_reason"}.
    prompt: how the clusters were written for the backend's context (pipeline.roles.forms.FittedRequest:
    form, prompt_tokens, token_count, context_tokens, context_source, reply_tokens).
    """

    ok: bool
    done: bool
    modifications: list[Modification]
    goal_clusters: np.ndarray
    dropped: list[dict] = field(default_factory=list)
    reply: dict = field(default_factory=dict)
    prompt: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"ok": self.ok, "done": self.done, "modifications": [m.to_dict() for m in self.modifications],
                "dropped": self.dropped, "reply": self.reply, "prompt": self.prompt}


def _short(obj: Any) -> Any:
    return short_json(obj, 200)


def generate_subgoal(prompt: str, clusters: np.ndarray, backend: LLMBackend, config: SubgoalConfig | None = None,
                     *, clusters_llm: np.ndarray | None = None, unavailable: list[dict] | None = None,
                     log: Callable[[dict], None] | None = None) -> SubgoalResult:
    """One sub-goal for ``prompt`` from clusters (K, P, 3) float metres, ordered bottom first.

    clusters_llm: (K, L, 3) view for the prompt; default the first ``config.llm_points`` of each cluster.
    unavailable: modifications the robot could not make at this state (the reasoner is told).
    """
    cfg = config or SubgoalConfig()
    arr = np.asarray(clusters, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] < 1 or not np.isfinite(arr).all():
        raise InputError("clusters must be a finite (K, P, 3) array", field="clusters", value=getattr(arr, "shape", None))
    view = np.asarray(clusters_llm, dtype=np.float64) if clusters_llm is not None else arr[:, : cfg.llm_points]
    reply, fitted = ask_fitted(lambda form: subgoal_request(prompt, view, units=cfg.units, unavailable=unavailable,
                                                            form=form, volume=cfg.volume),
                               backend, cfg.reply_tokens, log=log)
    why = reply.value.get("reason") if reply.ok and isinstance(reply.value, dict) else None
    summary = {"ok": reply.ok, "attempts": reply.attempts, "reason": reply.reason,
               "answer_reason": why[:500] if isinstance(why, str) else None}
    goal = arr.copy()
    if not reply.ok:
        return SubgoalResult(ok=False, done=False, modifications=[], goal_clusters=goal.astype(np.float32),
                             reply=summary, prompt=fitted.to_dict())
    value = reply.value if isinstance(reply.value, dict) else {}
    done = value.get("done") is True
    raw_mods = value.get("modifications")
    raw_mods = raw_mods if isinstance(raw_mods, list) else []
    applied: list[Modification] = []
    dropped: list[dict] = []
    for n, item in enumerate(raw_mods):
        if done:
            dropped.append({"modification": _short(item), "reason": "the reply says done; refinement ends"})
            continue
        if len(applied) >= cfg.max_modifications:
            dropped.append({"modification": _short(item), "reason": f"more than {cfg.max_modifications} modifications"})
            continue
        try:
            mod = Modification.from_dict(item, n_clusters=len(arr), volume=cfg.volume)
            goal = apply_modification(goal, mod)
        except (InputError, ValueError, TypeError) as e:
            dropped.append({"modification": _short(item), "reason": str(e)})
            continue
        applied.append(mod)
    result = SubgoalResult(ok=True, done=done, modifications=applied, goal_clusters=goal.astype(np.float32),
                           dropped=dropped, reply=summary, prompt=fitted.to_dict())
    if log is not None:
        try:
            log({"type": "subgoal", **result.to_dict()})
        except Exception:
            pass
    return result
