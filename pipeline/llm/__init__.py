"""LLM backends behind one interface: ask for JSON matching a schema, get a validated reply.

``make_backend(name, **options)``: 'rule' (the rule-based reasoner, pipeline.reasoner: not an LLM;
the offline default), 'openai' (any OpenAI-compatible server), 'gemini', 'gguf' (llama-cpp-python
in-process), 'replay' (the reply cache only). BACKENDS is the one registry: a name maps to a loader of the
backend's class, so option checks, the pre-flight and construction all read the same entry and a
backend module is imported only when used. A new backend registers
``BACKENDS.register("name")(lambda: MyBackend)``.
"""

from __future__ import annotations

import importlib
import inspect
from typing import Callable

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry

from .base import ROLES, BackendError, LLMBackend, LLMReply, LLMRequest, ReplyCache

BACKENDS: Registry[type] = Registry("LLM backend")  # name -> loader of the backend's class (imported on use)


def _lazy(module: str, cls: str) -> Callable[[], type]:
    """A loader of class ``cls`` of the module at full path ``module``, imported on the first call."""

    def load() -> type:
        return getattr(importlib.import_module(module), cls)

    load.__doc__ = f"{module}.{cls}"
    return load


# The rule-based reasoner lives above the transports (pipeline.reasoner); this path is llm's only reference to it.
for _name, _module, _cls in (("rule", "pipeline.reasoner.rule", "RuleReasoner"),
                             ("openai", f"{__name__}.openai_compat", "OpenAICompatBackend"),
                             ("gemini", f"{__name__}.gemini", "GeminiBackend"), ("gguf", f"{__name__}.gguf", "GGUFBackend"),
                             ("replay", f"{__name__}.replay", "ReplayBackend")):
    BACKENDS.register(_name)(_lazy(_module, _cls))


def backend_class(name: str) -> type:
    """The class behind a registered backend name (an InputError listing the names for an unknown one)."""
    return BACKENDS.get(name)()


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
    return _checked_class(name, options)(**options)


def preflight(name: str, **options) -> None:
    """Check, before any world runs, that backend ``name`` with ``options`` can answer at all: InputError
    (exit 2, one line) for no API key, no server at the URL, no model file. Unknown options fail as in
    ``make_backend``."""
    _checked_class(name, options).preflight(**options)


__all__ = ["make_backend", "preflight", "BACKENDS", "LLMBackend", "LLMRequest", "LLMReply", "BackendError", "ReplyCache", "ROLES"]
