"""Gemini (the paper's model family) over its REST generateContent API, in JSON response mode."""

from __future__ import annotations

import os

from .base import BackendError, LLMBackend, LLMRequest
from ._http import get_json, post_json
from .tokens import ContextBudget

KEY_ENVS = ("GEMINI_API_KEY", "GOOGLE_API_KEY")
# input-token limits Google publishes for its models (prefix match, longest first); others: ask models/{model}
INPUT_LIMITS = {"gemini-1.5-pro": 2_097_152, "gemini-1.5-flash": 1_048_576, "gemini-2.0-flash": 1_048_576,
                "gemini-2.5": 1_048_576, "gemini-1.0-pro": 30_720, "gemini-pro": 30_720}


class GeminiBackend(LLMBackend):
    """POST {base_url}/models/{model}:generateContent; the key comes from GEMINI_API_KEY or GOOGLE_API_KEY.

    Chat messages map to ``contents`` with roles "user" and "model"; the reply text is the
    concatenated ``candidates[0].content.parts[*].text``. A missing key is reported by ``ask``
    as a failed reply, never raised.
    """

    name = "gemini"

    def __init__(self, model: str = "gemini-1.5-flash", *,
                 base_url: str = "https://generativelanguage.googleapis.com/v1beta", timeout: float = 120.0,
                 temperature: float = 0.0, max_tokens: int = 2048, max_retries: int = 2,
                 cache_dir: str | None = None, context: int | None = None):
        super().__init__(model, max_retries=max_retries, cache_dir=cache_dir, context=context)
        self.base_url = str(base_url).rstrip("/")
        self.timeout = float(timeout)
        self.temperature = float(temperature)
        self.max_tokens = int(max_tokens)

    @classmethod
    def preflight(cls, **options) -> None:
        from pipeline.common.errors import InputError

        if not any(os.environ.get(k) for k in KEY_ENVS):
            raise InputError("the 'gemini' LLM backend needs an API key: set GEMINI_API_KEY (or GOOGLE_API_KEY)",
                             field="GEMINI_API_KEY")

    def _key(self) -> str | None:
        return next((os.environ[k] for k in KEY_ENVS if os.environ.get(k)), None)

    def _query_context(self) -> ContextBudget | None:
        key = self._key()
        if key:
            try:
                meta = get_json(f"{self.base_url}/models/{self.model}", {"x-goog-api-key": key}, timeout=5.0)
                if isinstance(meta.get("inputTokenLimit"), int):
                    return ContextBudget(meta["inputTokenLimit"] + int(meta.get("outputTokenLimit") or 0),
                                         "Gemini models/{model} inputTokenLimit + outputTokenLimit")
            except BackendError:
                pass
        for prefix in sorted(INPUT_LIMITS, key=len, reverse=True):
            if self.model.startswith(prefix):
                return ContextBudget(INPUT_LIMITS[prefix] + self.max_tokens, f"published input limit of {prefix}")
        return None

    def build_body(self, messages: list[dict], max_tokens: int | None = None) -> dict:
        contents = [{"role": "model" if m["role"] == "assistant" else "user", "parts": [{"text": m["content"]}]}
                    for m in messages]
        return {"contents": contents,
                "generationConfig": {"responseMimeType": "application/json", "temperature": self.temperature,
                                     "maxOutputTokens": self.max_tokens if max_tokens is None else int(max_tokens)}}

    def _complete(self, messages: list[dict], request: LLMRequest, max_tokens: int | None = None) -> str:
        key = self._key()
        if not key:
            raise BackendError("no API key: set GEMINI_API_KEY or GOOGLE_API_KEY")
        url = f"{self.base_url}/models/{self.model}:generateContent"
        resp = post_json(url, self.build_body(messages, max_tokens), {"x-goog-api-key": key}, timeout=self.timeout)
        try:
            cand = resp["candidates"][0]
            parts = cand["content"]["parts"]
            text = "".join(p.get("text", "") for p in parts if isinstance(p, dict))
        except (KeyError, IndexError, TypeError):
            block = resp.get("promptFeedback") or resp.get("error") or str(resp)[:200]
            raise BackendError(f"no candidate text in the response: {block}") from None
        usage = resp.get("usageMetadata") or {}
        if isinstance(usage, dict) and isinstance(usage.get("candidatesTokenCount"), int):
            self.tokens_out += usage["candidatesTokenCount"]
        if isinstance(usage, dict) and isinstance(usage.get("promptTokenCount"), int):
            self.tokens_in += usage["promptTokenCount"]
        return text
