"""The one LLM interface: ask for a JSON object matching a schema, get back a validated value.

A backend only has to turn chat messages into reply text (``_complete``); everything else is here
and shared: JSON extraction from prose or code fences, JSON-schema validation plus per-role semantic
checks, retries with the validation error appended, the reply cache (exact replay without the
model) and logging of every request and reply. ``ask`` never raises for a bad reply, a timeout or a
connection error: after the last failure it returns ``LLMReply(ok=False, reason=...)``, with
``unreachable`` set when no attempt got any reply text (pipeline.llm.guard decides what that means).

Log records (passed to ``log(record)``) are plain JSON dicts with ``"type"`` one of
``llm_request``, ``llm_reply``, ``llm_result``; they never use the keys ``kind``, ``t`` or ``time``
so ``lambda r: writer.event("llm", **r)`` works.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pipeline.common.io import write_json

from .extract import extract_json
from .tokens import UNKNOWN, ContextBudget, estimate_tokens, messages_text_tokens
from .validate import validate_reply

ROLES = ("assistance", "planner", "removal", "termination", "subgoal", "rating")

LogFn = Callable[[dict], None]


MIN_REPLY_TOKENS = 256  # a request is sent only with room for at least this many reply tokens (or max_tokens)


class BackendError(Exception):
    """A transport failure (timeout, connection refused, HTTP error, bad envelope). Caught by ``ask``."""


class ContextExceeded(BackendError):
    """The server refused the request as longer than its context, and named that context (``tokens``)."""

    def __init__(self, message: str, tokens: int):
        super().__init__(message)
        self.tokens = int(tokens)


@dataclass
class LLMRequest:
    """One question to a reasoner.

    role: one of ROLES. prompt: the full prompt text. schema: JSON schema of the reply object.
    payload: the same facts as structured data, for non-LLM reasoners (e.g. {"shape_prompt": ...,
    "occupancy": [[i, j, k], ...], "clusters": (10, 50, 3) nested list}).
    """

    role: str
    prompt: str
    schema: dict
    payload: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {self.role!r}")

    def request_hash(self) -> str:
        """sha256 of (role, prompt, schema): what the request asks, independent of who answers."""
        blob = json.dumps([self.role, self.prompt, self.schema], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def cache_key(self, backend: str, model: str) -> str:
        """sha256 of (backend, model, role, prompt, schema): the reply cache key."""
        blob = json.dumps([backend, model, self.role, self.prompt, self.schema], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()


@dataclass
class LLMReply:
    """The outcome of ``ask``: ok with a validated ``value``, or not ok with the ``reason``.

    raw: every reply text received (one per attempt; empty strings for transport failures).
    """

    ok: bool
    value: dict | None
    raw: list[str]
    attempts: int
    reason: str | None = None
    cached: bool = False
    not_sent: bool = False  # the request could not fit the backend's known context, so it was never sent
    unreachable: bool = False  # every attempt failed in transport (no reply text at all): the backend is not answering

    def to_dict(self) -> dict:
        out = {"ok": self.ok, "value": self.value, "raw": list(self.raw), "attempts": self.attempts,
               "reason": self.reason}
        return {**out, "unreachable": True} if self.unreachable else out


class ReplyCache:
    """Replies stored as JSON files ``<folder>/<cache_key>.json``, so a trial replays without the model."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def get(self, key: str) -> dict | None:
        p = self.path(key)
        if not p.exists():
            return None
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def find(self, request_hash: str, backend: str | None = None, model: str | None = None) -> dict | None:
        """The first stored entry for this request (any backend/model unless given), or None."""
        if not self.folder.is_dir():
            return None
        for p in sorted(self.folder.glob("*.json")):
            try:
                rec = json.loads(p.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if rec.get("request_hash") != request_hash:
                continue
            if backend is not None and rec.get("backend") != backend:
                continue
            if model is not None and rec.get("model") != model:
                continue
            return rec
        return None

    def put(self, key: str, record: dict) -> None:
        write_json(self.path(key), record)


def retry_message(error: str) -> str:
    """The user turn appended after an invalid reply."""
    return (f"Your previous reply was not valid: {error}\n"
            "Reply again with only one JSON object that matches the required format.")


class LLMBackend:
    """Base of every reasoner. Subclasses set ``name``/``model`` and implement ``_complete``.

    max_retries: extra attempts after the first invalid reply (total attempts = 1 + max_retries).
    cache_dir: folder of the reply cache; a hit returns the stored reply without calling the model.
    context: the model's context in tokens (prompt and reply together) when the user knows it; else the
    backend asks its server (``_query_context``) or stays unknown. A request that a known context
    cannot hold is never sent; one that fits gets ``max_tokens`` cut to the room left.
    """

    name = "base"
    is_llm = True  # False for the rule-based reasoner
    max_tokens = 1024  # reply tokens asked for; backends with a max_tokens option set it

    def __init__(self, model: str = "", *, max_retries: int = 2, cache_dir: str | Path | None = None,
                 context: int | None = None):
        self.model = str(model)
        if int(max_retries) < 0:
            raise ValueError("max_retries must be 0 or more")
        if context is not None and int(context) < 1:
            raise ValueError("context must be a positive number of tokens")
        self.max_retries = int(max_retries)
        self.cache = ReplyCache(cache_dir) if cache_dir else None
        self._budget: ContextBudget | None = (ContextBudget(int(context), "option context")
                                              if context is not None else None)
        self.calls = 0  # model calls made (cache hits excluded)
        self.tokens_out = 0  # completion tokens reported by the server, where it reports them
        self.tokens_in = 0  # prompt tokens reported by the server, where it reports them
        self.seconds = 0.0  # wall time spent in _complete

    # --- to implement -------------------------------------------------------------------------
    def _complete(self, messages: list[dict], request: LLMRequest) -> str:
        """Send chat ``messages`` [{"role": "user"|"assistant", "content": str}] and return the reply text.

        Raise BackendError for transport failures.
        """
        raise NotImplementedError

    @classmethod
    def preflight(cls, **options) -> None:
        """Raise InputError, in a second or two and before any world runs, where a backend built with
        ``options`` could not answer at all (no key, no server, no model file). Default: nothing to check."""

    def _query_context(self) -> ContextBudget | None:
        """The context the backend itself reports (a server endpoint, a loaded model), or None."""
        return None

    def _tokenize_count(self, text: str) -> int | None:
        """Tokens of ``text`` by the model's own tokenizer, or None where the backend has none."""
        return None

    # --- shared -------------------------------------------------------------------------------
    def describe(self) -> dict:
        return {"backend": self.name, "model": self.model, "is_llm": self.is_llm}

    def context_budget(self) -> ContextBudget:
        """The context this backend holds: the ``context`` option, else what it reports (asked once), else unknown."""
        if self._budget is None:
            try:
                self._budget = self._query_context() or UNKNOWN
            except Exception:  # a probe that fails leaves the context unknown; it never takes a trial down
                self._budget = UNKNOWN
        return self._budget

    def learn_context(self, tokens: int, source: str) -> None:
        """Record a context the server revealed (e.g. in a "request too long" error)."""
        self._budget = ContextBudget(int(tokens), source)

    def count_tokens(self, messages: list[dict]) -> tuple[int, str]:
        """Tokens that chat ``messages`` take, and how they were counted ("tokenizer" or "estimate")."""
        texts = [str(m.get("content", "")) for m in messages]
        try:
            exact = [self._tokenize_count(t) for t in texts]
        except Exception:
            exact = [None]
        if all(isinstance(n, int) for n in exact):
            counts = iter(exact)
            return messages_text_tokens(messages, lambda _t: next(counts)), "tokenizer"
        return messages_text_tokens(messages, estimate_tokens), "estimate"

    def _fit_messages(self, messages: list[dict], request: LLMRequest, attempt: int,
                      reason: str | None) -> tuple[list[dict] | None, dict]:
        """The messages to send at this attempt (a retry without the previous reply where the full one does
        not fit) and their budget record; (None, record) when nothing fits the known context."""
        budget = self.context_budget()
        want = int(self.max_tokens)
        floor = min(want, MIN_REPLY_TOKENS)
        candidates = [messages]
        if attempt and len(messages) > 1:  # shorter retries: the error without the previous reply, then shortened
            for cut in (2000, 400):
                candidates.append([{"role": "user", "content": request.prompt + "\n\n"
                                    + retry_message((reason or "")[:cut])}])
        record: dict = {"context_tokens": budget.tokens, "context_source": budget.source}
        if not budget.known:  # nothing to fit: the cheap estimate is recorded, the tokenizer is not asked
            return messages, {**record, "prompt_tokens": messages_text_tokens(messages, estimate_tokens),
                              "token_count": "estimate", "max_tokens": want}
        for msgs in candidates:
            n, how = self.count_tokens(msgs)
            record.update(prompt_tokens=n, token_count=how)
            room = budget.tokens - n
            if room >= floor:
                return msgs, {**record, "max_tokens": min(want, room), "retry_form": "full" if msgs is messages
                              else "without the previous reply"}
        record["not_sent"] = (f"the request takes {record['prompt_tokens']} tokens ({record['token_count']}) and "
                              f"its reply needs {floor}: more than the {budget.tokens}-token context "
                              f"({budget.source}); not sent")
        return None, record

    def _log(self, log: LogFn | None, record: dict) -> None:
        if log is None:
            return
        try:
            log({**self.describe(), **record})
        except Exception:  # a failing logger must not take the trial down
            pass

    def ask(self, request: LLMRequest, log: LogFn | None = None) -> LLMReply:
        """Ask ``request``; return a validated reply or ok=False with the reason. Never raises for replies."""
        key = request.cache_key(self.name, self.model)
        if self.cache is not None:
            hit = self.cache.get(key)
            if hit is not None and "reply" in hit:
                reply = _reply_from_record(hit)
                self._log(log, {"type": "llm_result", "role": request.role, "cached": True, "key": key,
                                "prompt": request.prompt, **reply.to_dict()})
                return reply
        messages = [{"role": "user", "content": request.prompt}]
        raw: list[str] = []
        reason = None
        attempts = 0
        value = None
        not_sent = refused = False
        transport_failures = 0
        for attempt in range(1 + self.max_retries):
            to_send, budget = self._fit_messages(messages, request, attempt, reason)
            if to_send is None:
                reason, not_sent = budget["not_sent"], attempt == 0
                self._log(log, {"type": "llm_request", "role": request.role, "attempt": attempt + 1, "sent": False,
                                **budget})
                break
            attempts = attempt + 1
            self._log(log, {"type": "llm_request", "role": request.role, "attempt": attempts, "sent": True, **budget,
                            "messages": to_send if attempt else None, "prompt": request.prompt if not attempt else None})
            cap = budget["max_tokens"] if budget["context_tokens"] is not None else None
            t0 = time.perf_counter()
            try:
                text = (self._complete(to_send, request, max_tokens=cap) if cap is not None
                        else self._complete(to_send, request))
                if not isinstance(text, str):
                    raise BackendError(f"backend returned {type(text).__name__}, not text")
            except Exception as e:  # transport errors, and backend bugs, which must not crash a trial either
                self.seconds += time.perf_counter() - t0
                self.calls += 1
                reason = (f"backend error: {e}" if isinstance(e, BackendError)
                          else f"backend failure: {type(e).__name__}: {e}")
                raw.append("")
                transport_failures += isinstance(e, BackendError) and not isinstance(e, ContextExceeded)
                self._log(log, {"type": "llm_reply", "role": request.role, "attempt": attempts, "raw": "",
                                "valid": False, "error": reason})
                if isinstance(e, ContextExceeded):  # the same request cannot succeed; the caller may refit it
                    self.learn_context(e.tokens, "the server's context error")
                    refused = True
                    break
                continue  # retried with the same messages
            self.seconds += time.perf_counter() - t0
            self.calls += 1
            raw.append(text)
            try:
                obj = extract_json(text)
                errors = validate_reply(request.role, obj, request.schema)
            except ValueError as e:
                obj, errors = None, [str(e)]
            if not errors:
                value = obj
                reason = None
                self._log(log, {"type": "llm_reply", "role": request.role, "attempt": attempts, "raw": text,
                                "valid": True})
                break
            reason = "; ".join(errors)[:2000]
            self._log(log, {"type": "llm_reply", "role": request.role, "attempt": attempts, "raw": text,
                            "valid": False, "error": reason})
            messages = to_send + [{"role": "assistant", "content": text[:4000]},
                                  {"role": "user", "content": retry_message(reason)}]
        reply = LLMReply(ok=value is not None, value=value, raw=raw, attempts=attempts, not_sent=not_sent,
                         unreachable=value is None and attempts > 0 and transport_failures == attempts,
                         reason=None if value is not None else (reason if not_sent else
                                                                f"rejected after {attempts} attempt(s): {reason}"))
        self._log(log, {"type": "llm_result", "role": request.role, "cached": False, "key": key, **reply.to_dict()})
        # a request that never got through, or that a refit may still answer, is not an answer to keep
        if self.cache is not None and not (not_sent or refused or reply.unreachable):
            self.cache.put(key, {"backend": self.name, "model": self.model, "role": request.role,
                                 "request_hash": request.request_hash(), "prompt": request.prompt,
                                 "schema": request.schema, "reply": reply.to_dict()})
        return reply


def _reply_from_record(rec: dict) -> LLMReply:
    r = rec["reply"]
    return LLMReply(ok=bool(r.get("ok")), value=r.get("value"), raw=list(r.get("raw") or []),
                    attempts=int(r.get("attempts") or 0), reason=r.get("reason"), cached=True)


def reply_from_cache_record(rec: dict) -> LLMReply:
    """Rebuild an LLMReply from a stored cache record (used by the replay backend)."""
    return _reply_from_record(rec)


__all__ = ["ROLES", "LLMRequest", "LLMReply", "LLMBackend", "BackendError", "ContextExceeded", "ReplyCache",
           "LogFn", "retry_message", "MIN_REPLY_TOKENS"]
