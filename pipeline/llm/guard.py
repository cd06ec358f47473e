"""What happens when a reasoner that was asked for stops answering: the run fails, or, only when the
user asked for it (``--fallback rule``), the rule-based reasoner answers instead, recorded.

A backend "stops answering" when every attempt of a request failed in transport (connection refused,
timeout, HTTP error: ``LLMReply.unreachable``). A reply that came back but was invalid is not that:
it stays a failed reply, which the planner and the refine stage already handle.
"""

from __future__ import annotations

from .base import LLMBackend, LLMReply, LLMRequest, LogFn

FALLBACKS = ("rule",)  # reasoners a run may fall back to


class BackendUnavailable(RuntimeError):
    """The reasoner asked for stopped answering and no fallback was asked for (the run fails with this)."""

    def __init__(self, backend: str, role: str, reason: str | None):
        self.backend, self.role, self.reason = backend, role, reason
        super().__init__(f"the LLM backend '{backend}' stopped answering ({role} request): {reason}. "
                         "Start it again and resume, or run with --fallback rule to let the rule-based "
                         "reasoner answer instead")


class GuardedBackend:
    """``backend`` whose unreachable replies raise BackendUnavailable, or are answered by ``fallback``.

    Everything else (calls, seconds, describe, cache...) is the wrapped backend's."""

    def __init__(self, backend: LLMBackend, fallback: LLMBackend | None = None):
        self._backend = backend
        self._fallback = fallback
        self.fallback_replies = 0

    def __getattr__(self, name: str):
        return getattr(self._backend, name)

    def describe(self) -> dict:
        out = self._backend.describe()
        if self._fallback is not None:
            out = {**out, "fallback": self._fallback.name, "fallback_replies": self.fallback_replies}
        return out

    def ask(self, request: LLMRequest, log: LogFn | None = None) -> LLMReply:
        reply = self._backend.ask(request, log=log)
        if not reply.unreachable:
            return reply
        if self._fallback is None:
            raise BackendUnavailable(self._backend.name, request.role, reply.reason)
        self.fallback_replies += 1
        if log is not None:
            log({"type": "llm_fallback", "role": request.role, "backend": self._backend.name,
                 "fallback": self._fallback.name, "reason": reply.reason})
        return self._fallback.ask(request, log=log)


def check_fallback(fallback: str | None, field: str = "fallback") -> str | None:
    """``fallback`` if it is None or a name in FALLBACKS, else an InputError naming ``field``."""
    if fallback is not None and fallback not in FALLBACKS:
        from pipeline.common.errors import InputError

        raise InputError(f"unknown fallback reasoner. Available: {', '.join(FALLBACKS)}", field=field,
                         value=fallback)
    return fallback


def guarded(backend: LLMBackend, fallback: str | None = None, **fallback_options) -> LLMBackend | GuardedBackend:
    """``backend`` guarded as the module says; the rule-based reasoner needs no guard (it always answers).

    ``fallback``: None (fail) or a name in FALLBACKS; ``fallback_options`` go to that reasoner."""
    check_fallback(fallback)
    if not getattr(backend, "is_llm", True):
        return backend
    if fallback is None:
        return GuardedBackend(backend)
    from . import make_backend

    return GuardedBackend(backend, make_backend(fallback, **fallback_options))
