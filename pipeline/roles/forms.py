"""The text forms of the clusters in a prompt, and fitting a request to the backend's context.

The paper's form (every cluster as 50 "point at (x, y, z)" with 0.1 mm) is about 10k tokens: it fits
Gemini, not the 2k-8k contexts local servers start with. Where it does not fit, the most faithful
form that does is used, keeping the cluster order and geometry: integer millimetres, then fewer
points per cluster (a prefix of perception's farthest-point order is a farthest-point sample), then
per-cluster summaries (centroid, extents, principal axis). The form used is recorded with the reply.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

from pipeline.common.errors import InputError
from pipeline.llm.base import LLMBackend, LLMReply, LLMRequest, LogFn
from pipeline.llm.tokens import UNKNOWN


@dataclass(frozen=True)
class ClusterForm:
    """How clusters are written: ``points`` per cluster (None: a summary line each) with ``decimals``
    (None: the units' default, 0.1 mm)."""

    name: str
    points: int | None
    decimals: int | None

    def text(self, clusters_llm, units: str = "mm") -> str:
        from pipeline.perception.text import clusters_summary_text, clusters_to_text

        if self.points is None:
            return clusters_summary_text(clusters_llm, units=units, decimals=self.decimals or 0)
        return clusters_to_text(clusters_llm, units=units, decimals=self.decimals, points=self.points)


PAPER_FORM = ClusterForm("paper", 50, None)
CLUSTER_FORMS: tuple[ClusterForm, ...] = (
    PAPER_FORM,
    ClusterForm("points-50-mm", 50, 0),
    ClusterForm("points-25-mm", 25, 0),
    ClusterForm("points-12-mm", 12, 0),
    ClusterForm("points-6-mm", 6, 0),
    ClusterForm("summary", None, 0),
)  # most faithful first: the first that fits is used


def cluster_form(form: str | ClusterForm) -> ClusterForm:
    """The form named ``form`` (or ``form`` itself)."""
    if isinstance(form, ClusterForm):
        return form
    for f in CLUSTER_FORMS:
        if f.name == form:
            return f
    raise InputError(f"unknown cluster text form; known: {', '.join(f.name for f in CLUSTER_FORMS)}",
                     field="form", value=form)


class PromptDoesNotFit(InputError):
    """Even the smallest form of a request is longer than the backend's context allows."""


@dataclass
class FittedRequest:
    """A request in the form chosen for the backend's budget, and the numbers it was chosen by."""

    request: LLMRequest
    form: str
    prompt_tokens: int | None
    token_count: str
    context_tokens: int | None
    context_source: str
    reply_tokens: int

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("request")
        return d


def fit_request(build: Callable[[ClusterForm], LLMRequest], backend: LLMBackend, reply_tokens: int = 512,
                forms: tuple[ClusterForm, ...] = CLUSTER_FORMS) -> FittedRequest:
    """The request ``build(form)`` in the most faithful form whose prompt plus ``reply_tokens`` fits the
    backend's context (the paper's form where the context is unknown or large; for the replay backend,
    the form that was recorded). Raises PromptDoesNotFit, naming the budget, when none fits."""
    recorded = getattr(backend, "recorded", None)
    if callable(recorded):
        for form in forms:
            request = build(form)
            if recorded(request):
                return FittedRequest(request, form.name, None, "recorded", None, "the recorded trial", reply_tokens)
        return FittedRequest(build(forms[0]), forms[0].name, None, "not counted", None, "the recorded trial",
                             reply_tokens)
    budget = backend.context_budget() if hasattr(backend, "context_budget") else UNKNOWN  # duck-typed reasoners too
    if not budget.known or not getattr(backend, "is_llm", True):
        return FittedRequest(build(forms[0]), forms[0].name, None, "not counted", budget.tokens, budget.source,
                             reply_tokens)
    sizes = []
    for form in forms:
        request = build(form)
        n, how = backend.count_tokens([{"role": "user", "content": request.prompt}])
        sizes.append(f"{form.name} {n}")
        if n + reply_tokens <= budget.tokens:
            return FittedRequest(request, form.name, n, how, budget.tokens, budget.source, reply_tokens)
    raise PromptDoesNotFit(f"the {request.role} prompt does not fit the {budget.tokens}-token context "
                           f"({budget.source}) in any form with {reply_tokens} tokens left for the reply (prompt "
                           f"tokens by form: {', '.join(sizes)}); not sent. Give the model a larger context "
                           "(llama.cpp: --n_ctx; Ollama: num_ctx) or use another model")


def ask_fitted(build: Callable[[ClusterForm], LLMRequest], backend: LLMBackend, reply_tokens: int = 512,
               log: LogFn | None = None) -> tuple[LLMReply, FittedRequest]:
    """Fit the request, ask it; where the server refused it as too long and named its context, refit to
    that context and ask once more. Returns the reply and the fitted request that got it."""
    fitted = fit_request(build, backend, reply_tokens)
    reply = backend.ask(fitted.request, log=log)
    after = backend.context_budget() if hasattr(backend, "context_budget") else UNKNOWN
    if not reply.ok and after.known and after.tokens != fitted.context_tokens:
        fitted = fit_request(build, backend, reply_tokens)
        reply = backend.ask(fitted.request, log=log)
    return reply, fitted


__all__ = ["ClusterForm", "CLUSTER_FORMS", "PAPER_FORM", "cluster_form", "FittedRequest", "fit_request",
           "ask_fitted", "PromptDoesNotFit"]
