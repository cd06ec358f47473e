"""LLM backends behind one interface: ask for JSON matching a schema, get a validated reply.

``make_backend(name, **options)``: 'rule' (the rule-based reasoner, not an LLM; the offline default),
'openai' (any OpenAI-compatible server), 'gemini', 'gguf' (llama-cpp-python in-process),
'replay' (the reply cache only).
"""

from __future__ import annotations

import inspect

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry

from .base import ROLES, BackendError, LLMBackend, LLMReply, LLMRequest, ReplyCache

BACKENDS: Registry[LLMBackend] = Registry("LLM backend")


@BACKENDS.register("rule")
def _rule(**options) -> LLMBackend:
    from .rule import RuleReasoner
    return RuleReasoner(**options)


@BACKENDS.register("openai")
def _openai(**options) -> LLMBackend:
    from .openai_compat import OpenAICompatBackend
    return OpenAICompatBackend(**options)


@BACKENDS.register("gemini")
def _gemini(**options) -> LLMBackend:
    from .gemini import GeminiBackend
    return GeminiBackend(**options)


@BACKENDS.register("gguf")
def _gguf(**options) -> LLMBackend:
    from .gguf import GGUFBackend
    return GGUFBackend(**options)


@BACKENDS.register("replay")
def _replay(**options) -> LLMBackend:
    from .replay import ReplayBackend
    return ReplayBackend(**options)


def backend_class(name: str) -> type:
    """The class behind a registered backend name (for option help and validation)."""
    from . import gemini, gguf, openai_compat, replay, rule
    classes = {"rule": rule.RuleReasoner, "openai": openai_compat.OpenAICompatBackend,
               "gemini": gemini.GeminiBackend, "gguf": gguf.GGUFBackend, "replay": replay.ReplayBackend}
    BACKENDS.get(name)
    return classes[name]


def _checked_class(name: str, options: dict) -> type:
    """The class of backend ``name``; unknown names or options are InputErrors listing the valid ones."""
    cls = backend_class(name)
    valid = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise InputError(f"unknown option(s) {', '.join(unknown)} for LLM backend '{name}'. Valid: {', '.join(valid)}")
    return cls


def make_backend(name: str, **options) -> LLMBackend:
    """Build backend ``name`` with ``options``; unknown names or options are InputErrors listing valid ones."""
    _checked_class(name, options)
    return BACKENDS.create(name, **options)


def preflight(name: str, **options) -> None:
    """Check, before any world runs, that backend ``name`` with ``options`` can answer at all: InputError
    (exit 2, one line) for no API key, no server at the URL, no model file. Unknown options fail as in
    ``make_backend``."""
    _checked_class(name, options).preflight(**options)


__all__ = ["make_backend", "preflight", "BACKENDS", "LLMBackend", "LLMRequest", "LLMReply", "BackendError", "ReplyCache", "ROLES"]
