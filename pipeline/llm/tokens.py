"""Token counts and context budgets: how many tokens a request takes, and how many the model holds.

The count comes from the backend's own tokenizer where it has one (llama.cpp's ``/tokenize``, an
in-process GGUF model); otherwise ``estimate_tokens`` gives an upper bound for the byte-level BPE
tokenizers of the usual open models, which split numbers into single digits (SmolLM2) or groups of
up to three (Llama 3): one token per digit, per punctuation mark, per newline run, and per word
piece of up to six letters, plus a safety margin. For the clusters' text it over-counts SmolLM2's
tokenizer by 10-20% (measured in tests/pipeline/llm/test_llm_budget.py's reference counts).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass

ESTIMATE_MARGIN = 1.1  # multiplies the estimate: tokenizers differ and the estimate must not fall short
MESSAGE_OVERHEAD = 8  # chat-template tokens per message (role markers, separators)
REQUEST_OVERHEAD = 32  # chat-template tokens per request (begin, a default system turn, assistant header)
WORD_PIECE = 6  # letters per estimated token in a run of letters

_PIECES = re.compile(r"\d|[^\W\d_]+|\n[ \t\n]*| {2,}|[^\w\s]|_")


def estimate_tokens(text: str) -> int:
    """An upper-bound estimate of the tokens ``text`` takes (no tokenizer needed)."""
    n = 0
    for m in _PIECES.finditer(text):
        piece = m.group()
        n += math.ceil(len(piece) / WORD_PIECE) if piece[0].isalpha() else 1
    n += sum(1 for ch in text if ord(ch) > 0x7F and not ch.isalpha())  # multi-byte symbols: bytes, not words
    return math.ceil(n * ESTIMATE_MARGIN)


def messages_text_tokens(messages: list[dict], count) -> int:
    """Tokens of chat ``messages`` with ``count(text) -> int`` for each content, plus the chat template's."""
    return REQUEST_OVERHEAD + sum(MESSAGE_OVERHEAD + int(count(str(m.get("content", "")))) for m in messages)


@dataclass(frozen=True)
class ContextBudget:
    """What a backend holds: ``tokens`` (prompt and completion together; None when unknown) and where
    that number came from (``source``: "option context", "llama.cpp /props", "error from the server", ...)."""

    tokens: int | None
    source: str

    @property
    def known(self) -> bool:
        return self.tokens is not None

    def to_dict(self) -> dict:
        return asdict(self)


UNKNOWN = ContextBudget(None, "unknown: the backend does not say and no context option was given")

_CONTEXT_ERROR = re.compile(r"maximum context length is (\d+) tokens", re.IGNORECASE)
_CONTEXT_ERROR_ALT = (re.compile(r"exceeds? the available context size[^0-9]*(\d+)", re.IGNORECASE),
                      re.compile(r"context (?:size|window|length)[^0-9]{0,40}(\d{3,7})", re.IGNORECASE))


def context_from_error(text: str) -> int | None:
    """The context size a server's "request too long" error names (OpenAI's and llama-cpp-python's
    "This model's maximum context length is N tokens", llama.cpp's "exceeds the available context size"),
    or None when the text is not such an error."""
    m = _CONTEXT_ERROR.search(text or "")
    if m:
        return int(m.group(1))
    if "context" not in (text or "").lower() or "exceed" not in (text or "").lower():
        return None
    for pattern in _CONTEXT_ERROR_ALT:
        m = pattern.search(text)
        if m:
            return int(m.group(1))
    return None


__all__ = ["estimate_tokens", "messages_text_tokens", "ContextBudget", "UNKNOWN", "context_from_error",
           "ESTIMATE_MARGIN", "MESSAGE_OVERHEAD", "REQUEST_OVERHEAD"]
