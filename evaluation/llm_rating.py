"""The LLM rating: survey question (1), 'How well does this shape match the prompt {shape}?', asked of
an LLM backend about the final clusters in the same point-cloud text form the sub-goal generator
uses (pipeline.roles.requests.rating_request), answered 1..5.

The backend's reply is validated here too (an integer 1..5, not a bool or a float); every exchange is
kept in the result, which goes into scores.json (the trial directory itself is never written).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

CLUSTERS_SHAPE = (10, 50, 3)
RATING_REPLY_TOKENS = 256  # context kept free for the rating reply when the clusters are fitted to it


@dataclass
class LLMRatingConfig:
    """Which backend rates the final clusters."""

    backend: str = "rule"  # pipeline.llm backend name: rule (offline default), openai, gemini, gguf; 'none' skips
    options: dict = field(default_factory=dict)  # keyword options for pipeline.llm.make_backend


@dataclass
class RatingResult:
    """scores.json's llm_rating block."""

    available: bool
    backend: str
    rating: int | None
    reason: str | None
    attempts: int
    exchanges: list[dict] = field(default_factory=list)  # prompts, raw replies and log lines

    def to_json(self) -> dict:
        return {"available": self.available, "backend": self.backend, "rating": self.rating,
                "reason": self.reason, "attempts": self.attempts, "exchanges": self.exchanges}


def valid_rating(value: Any) -> int | None:
    """The rating if ``value`` is an integer 1..5 (an integral float like 4.0 counts), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, np.integer)) and 1 <= int(value) <= 5:
        return int(value)
    if isinstance(value, float) and value.is_integer() and 1 <= value <= 5:
        return int(value)
    return None


def make_rating_backend(cfg: LLMRatingConfig):
    """The configured pipeline.llm backend, or (None, reason) when it cannot be made here."""
    try:
        from pipeline.llm import make_backend
    except ImportError as e:
        return None, f"pipeline.llm is not available in this checkout ({e})"
    from pipeline.common.errors import InputError

    try:
        return make_backend(cfg.backend, **dict(cfg.options)), None
    except InputError:
        raise  # an unknown backend or option is bad input (exit 2)
    except Exception as e:  # an unknown name or a backend whose model is missing: recorded, not fatal
        return None, f"LLM backend '{cfg.backend}' could not be made: {' '.join(str(e).split())}"


def rate_clusters(shape: str, clusters_llm: np.ndarray | None, backend, backend_name: str) -> RatingResult:
    """Ask ``backend`` to rate ``clusters_llm`` (10, 50, 3) float metres against ``shape``."""
    if backend is None:
        return RatingResult(False, backend_name, None, "no backend", 0)
    if clusters_llm is None:
        return RatingResult(False, backend_name, None, "the trial has no clusters to rate (no clusters.npz)", 0)
    arr = np.asarray(clusters_llm, dtype=np.float32)
    if arr.shape != CLUSTERS_SHAPE:
        return RatingResult(False, backend_name, None,
                            f"clusters_llm must be {CLUSTERS_SHAPE}, the trial has {arr.shape}", 0)
    try:
        from pipeline.roles.forms import PromptDoesNotFit, ask_fitted
        from pipeline.roles.requests import rating_request
    except ImportError as e:
        return RatingResult(False, backend_name, None, f"pipeline.roles.requests is not available ({e})", 0)
    log_lines: list[Any] = []

    def log(*args, **kwargs):
        entry = args[0] if len(args) == 1 and not kwargs else {"args": list(args), **kwargs}
        log_lines.append(entry)

    t0 = time.perf_counter()
    try:
        reply, fitted = ask_fitted(lambda form: rating_request(shape, arr, form=form), backend, RATING_REPLY_TOKENS,
                                   log=log)
    except PromptDoesNotFit as e:  # the backend's context cannot hold even the summary form: recorded, not sent
        return RatingResult(False, backend_name, None, str(e), 0, [{"role": "rating", "log": _plain(log_lines)}])
    except Exception as e:  # a backend must not crash scoring; record why
        return RatingResult(False, backend_name, None, f"backend raised {type(e).__name__}: {e}", 0,
                            [{"role": "rating", "log": _plain(log_lines)}])
    request = fitted.request
    exchange = {"role": request.role, "prompt": request.prompt, "raw": list(reply.raw or []),
                "ok": bool(reply.ok), "value": reply.value, "log": _plain(log_lines), "prompt_fit": fitted.to_dict(),
                "seconds": round(time.perf_counter() - t0, 4)}
    attempts = int(reply.attempts or 0)
    if not reply.ok or not isinstance(reply.value, dict):
        return RatingResult(False, backend_name, None, reply.reason or "the backend gave no valid reply", attempts,
                            [exchange])
    rating = valid_rating(reply.value.get("rating"))
    if rating is None:
        return RatingResult(False, backend_name, None,
                            f"the reply's rating is not an integer 1..5: {reply.value.get('rating')!r}", attempts,
                            [exchange])
    return RatingResult(True, backend_name, rating, reply.value.get("reason"), attempts, [exchange])


def _plain(obj: Any) -> Any:
    """Make log entries JSON-safe (unknown objects become their repr)."""
    from pipeline.common.io import dumps
    import json

    try:
        return json.loads(dumps(obj))
    except (TypeError, ValueError):
        return repr(obj)
