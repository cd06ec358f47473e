"""Replies from the reply cache only: a recorded trial replays exactly, without the model."""

from __future__ import annotations

from pathlib import Path

from pipeline.common.errors import InputError

from .base import LLMBackend, LLMReply, LLMRequest, LogFn, reply_from_cache_record


class ReplayBackend(LLMBackend):
    """Look every request up in ``cache_dir``; a miss is a failed reply that says so (never a model call).

    backend / model: those of the recording (exact key); when left empty, any recorded entry for the
    same (role, prompt, schema) is used.
    """

    name = "replay"

    def __init__(self, cache_dir: str = "", *, backend: str = "", model: str = "", max_retries: int = 0):
        if not cache_dir or not Path(cache_dir).is_dir():
            raise InputError("the replay backend needs an existing reply cache folder", field="cache_dir",
                             value=str(cache_dir))
        super().__init__(model, max_retries=max_retries, cache_dir=cache_dir)
        self.source_backend = backend or None
        self.source_model = model or None

    def describe(self) -> dict:
        return {**super().describe(), "replaying": self.source_backend, "cache_dir": str(self.cache.folder)}

    def _record(self, request: LLMRequest) -> dict | None:
        rec = None
        if self.source_backend and self.source_model is not None:
            rec = self.cache.get(request.cache_key(self.source_backend, self.source_model))
        if rec is None:
            rec = self.cache.find(request.request_hash(), self.source_backend, self.source_model)
        return rec if rec is not None and "reply" in rec else None

    def recorded(self, request: LLMRequest) -> bool:
        """Whether this exact request has a recorded reply (so a fitted prompt replays in the recorded form)."""
        return self._record(request) is not None

    def ask(self, request: LLMRequest, log: LogFn | None = None) -> LLMReply:
        rec = self._record(request)
        if rec is None:
            reply = LLMReply(ok=False, value=None, raw=[], attempts=0,
                             reason=f"replay cache miss: no recorded reply for this {request.role} request "
                                    f"(request hash {request.request_hash()[:12]}) in {self.cache.folder}")
        else:
            reply = reply_from_cache_record(rec)
        self._log(log, {"type": "llm_result", "role": request.role, "cached": True, "prompt": request.prompt,
                        **reply.to_dict()})
        return reply
