"""Any OpenAI-compatible chat-completions server: vLLM, Ollama, llama.cpp's server, OpenAI itself."""

from __future__ import annotations

import os
import re

from .base import BackendError, ContextExceeded, LLMBackend, LLMRequest
from ._http import get_json, post_json
from .grammar import grammar_schema
from .tokens import ContextBudget, context_from_error

OLLAMA_DEFAULT_CONTEXT = 2048  # Ollama's num_ctx where a model sets none (newer releases may give more)
PROBE_TIMEOUT = 3.0  # seconds for each context or tokenizer probe


class OpenAICompatBackend(LLMBackend):
    """POST {base_url}/chat/completions with the chat messages; the reply text is choices[0].message.content.

    base_url: e.g. "http://127.0.0.1:8080/v1" (llama.cpp), "http://127.0.0.1:11434/v1" (Ollama).
    api_key_env: environment variable holding the key (sent as a Bearer token when set).
    response_format: "json_object" (ask for JSON and pass the schema inside it, which llama.cpp's
    server turns into a grammar and Ollama ignores), "json_schema" (OpenAI / vLLM structured output;
    use it for api.openai.com, which rejects the extra key) or "none" (prompt only).
    context: the server's context in tokens; when not given it is read from the server where it says
    (llama.cpp's ``/props``, vLLM's ``max_model_len``, Ollama's ``num_ctx``), or learnt from the
    server's "maximum context length" error.
    """

    name = "openai"

    def __init__(self, model: str = "local", *, base_url: str = "http://127.0.0.1:8080/v1",
                 api_key_env: str = "OPENAI_API_KEY", timeout: float = 120.0, temperature: float = 0.0,
                 max_tokens: int = 1024, response_format: str = "json_object", seed: int | None = 0,
                 max_retries: int = 2, cache_dir: str | None = None, context: int | None = None):
        super().__init__(model, max_retries=max_retries, cache_dir=cache_dir, context=context)
        if response_format not in ("json_object", "json_schema", "none"):
            raise ValueError("response_format must be json_object, json_schema or none")
        self.base_url = str(base_url).rstrip("/")
        self.api_key_env = api_key_env
        self.timeout = float(timeout)
        self.temperature = float(temperature)
        self.max_tokens = int(max_tokens)
        self.response_format = response_format
        self.seed = seed
        self._tokenizer: str | None = None  # the tokenizer endpoint that answered ("" where none does)

    def describe(self) -> dict:
        return {**super().describe(), "base_url": self.base_url}

    @classmethod
    def preflight(cls, base_url: str = "http://127.0.0.1:8080/v1", **options) -> None:
        from pipeline.common.errors import InputError

        url = str(base_url).rstrip("/")
        try:
            get_json(f"{url}/models", timeout=PROBE_TIMEOUT)
        except BackendError as e:
            text = str(e)
            if text.startswith("HTTP "):  # a server answered (401, 404, ...): it is there
                if text.startswith(("HTTP 401", "HTTP 403")) and not os.environ.get(options.get("api_key_env")
                                                                                    or "OPENAI_API_KEY"):
                    raise InputError(f"the LLM server at {url} wants an API key: set "
                                     f"{options.get('api_key_env') or 'OPENAI_API_KEY'}", field="api_key_env") from None
                return
            raise InputError(f"no LLM server answers at {url} ({text}); start one (e.g. python -m llama_cpp.server "
                             "--model M.gguf --port 8080) or give --llm-option base_url=http://HOST:PORT/v1",
                             field="base_url") from None

    @property
    def server_root(self) -> str:
        """The server's address without the OpenAI ``/v1`` suffix (where llama.cpp and Ollama keep their own routes)."""
        return re.sub(r"/v1$", "", self.base_url)

    def _headers(self) -> dict:
        key = os.environ.get(self.api_key_env or "", "")
        return {"Authorization": f"Bearer {key}"} if key else {}

    def _query_context(self) -> ContextBudget | None:
        root, headers = self.server_root, self._headers()
        try:  # llama.cpp's server
            props = get_json(f"{root}/props", headers, timeout=PROBE_TIMEOUT)
            n = props.get("n_ctx") or (props.get("default_generation_settings") or {}).get("n_ctx")
            if isinstance(n, int) and n > 0:
                return ContextBudget(n, "llama.cpp server /props n_ctx")
        except BackendError:
            pass
        try:  # vLLM (and servers like it) list max_model_len with the model
            models = get_json(f"{self.base_url}/models", headers, timeout=PROBE_TIMEOUT).get("data") or []
            entries = [m for m in models if isinstance(m, dict)]
            mine = [m for m in entries if m.get("id") == self.model] or (entries if len(entries) == 1 else [])
            if mine and isinstance(mine[0].get("max_model_len"), int):
                return ContextBudget(mine[0]["max_model_len"], "server /v1/models max_model_len")
        except BackendError:
            pass
        try:  # Ollama
            show = post_json(f"{root}/api/show", {"model": self.model}, headers, timeout=PROBE_TIMEOUT)
            m = re.search(r"(?m)^\s*num_ctx\s+(\d+)", str(show.get("parameters") or ""))
            if m:
                return ContextBudget(int(m.group(1)), "Ollama /api/show num_ctx")
            if "modelfile" in show or "model_info" in show:
                return ContextBudget(OLLAMA_DEFAULT_CONTEXT, "Ollama's default num_ctx (the model sets none)")
        except BackendError:
            pass
        return None

    def _tokenize_count(self, text: str) -> int | None:
        root, headers = self.server_root, self._headers()
        routes = {"llama.cpp": (f"{root}/tokenize", {"content": text}),
                  "llama-cpp-python": (f"{root}/extras/tokenize/count", {"input": text, "model": self.model}),
                  "vllm": (f"{root}/tokenize", {"model": self.model, "prompt": text, "add_special_tokens": False})}
        if self._tokenizer == "":
            return None  # no endpoint answered before
        for name in [self._tokenizer] if self._tokenizer else list(routes):
            url, body = routes[name]
            try:
                resp = post_json(url, body, headers, timeout=PROBE_TIMEOUT)
            except BackendError:
                continue
            n = resp.get("count")
            if not isinstance(n, int) and isinstance(resp.get("tokens"), list):
                n = len(resp["tokens"])
            if isinstance(n, int):
                self._tokenizer = name
                return n
        if self._tokenizer is None:
            self._tokenizer = ""  # none answers: estimate from now on, without asking again
        return None

    def build_body(self, messages: list[dict], request: LLMRequest, max_tokens: int | None = None) -> dict:
        body = {"model": self.model, "messages": messages, "temperature": self.temperature,
                "max_tokens": self.max_tokens if max_tokens is None else int(max_tokens)}
        if self.seed is not None:
            body["seed"] = int(self.seed)
        if self.response_format == "json_object":
            body["response_format"] = {"type": "json_object", "schema": grammar_schema(request.schema)}
        elif self.response_format == "json_schema":
            body["response_format"] = {"type": "json_schema",
                                       "json_schema": {"name": request.role, "schema": grammar_schema(request.schema)}}
        return body

    def _complete(self, messages: list[dict], request: LLMRequest, max_tokens: int | None = None) -> str:
        try:
            resp = post_json(f"{self.base_url}/chat/completions", self.build_body(messages, request, max_tokens),
                             self._headers(), timeout=self.timeout)
        except BackendError as e:
            limit = context_from_error(str(e))
            if limit is not None:
                raise ContextExceeded(str(e), limit) from None
            raise
        try:
            content = resp["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise BackendError(f"unexpected response shape: {str(resp)[:200]}") from None
        usage = resp.get("usage") or {}
        if isinstance(usage, dict) and isinstance(usage.get("completion_tokens"), int):
            self.tokens_out += usage["completion_tokens"]
        if isinstance(usage, dict) and isinstance(usage.get("prompt_tokens"), int):
            self.tokens_in += usage["prompt_tokens"]
        if not isinstance(content, str):
            raise BackendError("message content is not text")
        return content
