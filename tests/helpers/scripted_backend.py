"""A backend that answers from a script: a list of reply texts, or a function of the request.

For tests and demos: it exercises the whole ask() path (extraction, validation, retries, cache, log)
without a model. An exception in the script is turned into a failed reply like any backend failure.
"""

from __future__ import annotations

from typing import Callable, Sequence

from pipeline.llm.base import BackendError, LLMBackend, LLMRequest


class ScriptedBackend(LLMBackend):
    """Replies ``replies[n]`` to the n-th call (cycling), or ``fn(request, messages)`` when given a function."""

    name = "scripted"

    def __init__(self, replies: Sequence[str] | Callable[[LLMRequest, list[dict]], str], *, max_retries: int = 2,
                 cache_dir: str | None = None, model: str = "script"):
        super().__init__(model, max_retries=max_retries, cache_dir=cache_dir)
        self.replies = replies
        self.seen: list[list[dict]] = []  # the messages of every call

    def _complete(self, messages: list[dict], request: LLMRequest) -> str:
        self.seen.append([dict(m) for m in messages])
        if callable(self.replies):
            return self.replies(request, messages)
        if not self.replies:
            raise BackendError("the script is empty")
        return self.replies[(len(self.seen) - 1) % len(self.replies)]
