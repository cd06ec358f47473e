"""A fake OpenAI-compatible chat server with a context limit, for the prompt-budget tests.

It counts tokens with its own tokenizer (a GPT-2-style pre-tokenizer with single digits, like SmolLM2's,
plus a chat template), rejects a request whose messages and ``max_tokens`` exceed its context the way
llama-cpp-python's server does (HTTP 400, "This model's maximum context length is N tokens..."), and
answers every role of the pipeline with a scripted reasoner: the prior's cells for the planner, a few
flattens and then done for the sub-goals. Optional llama.cpp routes: ``/props`` (n_ctx) and ``/tokenize``.
Runs on 127.0.0.1 in a thread; ``close()`` stops it.
"""

from __future__ import annotations

import json
import re
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

_PRETOKEN = re.compile(r"'(?:s|t|re|ve|m|ll|d)| ?[A-Za-z]+| ?\d| ?[^\sA-Za-z\d]+|\s+(?!\S)|\s+")
TEMPLATE_PER_MESSAGE = 5  # <|im_start|>role\n ... <|im_end|>\n
TEMPLATE_PER_REQUEST = 20  # a default system turn and the assistant header


def server_tokens(text: str) -> int:
    """The fake model's token count: one per pre-token, two for a word longer than eight letters."""
    return sum(2 if len(p.strip()) > 8 and p.strip().isalpha() else 1 for p in _PRETOKEN.findall(text))


def chat_tokens(messages: list[dict]) -> int:
    return TEMPLATE_PER_REQUEST + sum(TEMPLATE_PER_MESSAGE + server_tokens(str(m.get("content", ""))) for m in messages)


def _role_of(body: dict) -> str:
    schema = ((body.get("response_format") or {}).get("schema") or {})
    keys = set((schema.get("properties") or {}))
    for role, key in (("assistance", "need_help"), ("planner", "add"), ("removal", "remove"),
                      ("subgoal", "modifications"), ("rating", "rating"), ("termination", "done")):
        if key in keys:
            return role
    return "unknown"


@dataclass
class Seen:
    role: str
    prompt_tokens: int
    max_tokens: int
    accepted: bool
    clusters_lines: int = 0


@dataclass
class FakeLLMServer:
    """n_ctx: the context; props / tokenize: serve llama.cpp's /props and /tokenize; flattens: sub-goal
    replies that ask to flatten a cluster before the reasoner says done; invalid_first: the first sub-goal
    reply is not JSON (to exercise retries within the budget)."""

    n_ctx: int = 2048
    props: bool = True
    tokenize: bool = True
    flattens: int = 2
    invalid_first: bool = False
    seen: list[Seen] = field(default_factory=list)

    def __post_init__(self):
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def _send(self, status: int, payload: dict):
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):
                if self.path == "/props" and fake.props:
                    return self._send(200, {"default_generation_settings": {"n_ctx": fake.n_ctx}})
                self._send(404, {"error": "not found"})

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers.get("Content-Length") or 0)) or b"{}")
                if self.path == "/tokenize" and fake.tokenize:
                    return self._send(200, {"tokens": list(range(server_tokens(body.get("content", ""))))})
                if self.path != "/v1/chat/completions":
                    return self._send(404, {"error": "not found"})
                self._send(*fake.complete(body))

            def log_message(self, *args):
                pass

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()
        self._subgoals = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._server.server_address[1]}/v1"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)

    def complete(self, body: dict) -> tuple[int, dict]:
        messages = body.get("messages") or []
        n, want = chat_tokens(messages), int(body.get("max_tokens") or 0)
        role = _role_of(body)
        prompt = str(messages[0].get("content", "")) if messages else ""
        seen = Seen(role, n, want, n + want <= self.n_ctx, len(re.findall(r"(?m)^cluster \d+:", prompt)))
        self.seen.append(seen)
        if not seen.accepted:
            return 400, {"error": {"message": f"This model's maximum context length is {self.n_ctx} tokens. However, "
                                              f"you requested {n + want} tokens ({n} in the messages, {want} in the "
                                              "completion). Please reduce the length of the messages or completion.",
                                   "type": "invalid_request_error", "param": "messages",
                                   "code": "context_length_exceeded"}}
        content = json.dumps(self.answer(role, prompt))
        if role == "subgoal" and self.invalid_first and self._subgoals == 1 and len(messages) == 1:
            content = "I think the clay should be flatter."  # not JSON: the backend retries
        return 200, {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}],
                     "usage": {"prompt_tokens": n, "completion_tokens": server_tokens(content)}}

    def answer(self, role: str, prompt: str) -> dict:
        if role == "assistance":
            return {"need_help": True, "reason": "scripted: start from the prior"}
        if role == "planner":
            prior = re.search(r"not a rule; \d+ cells\): (\[.*\])", prompt)
            placed = re.search(r"placement order \(\d+ cells\):\n(.*)\n", prompt)
            done = json.loads(placed.group(1)) if placed and placed.group(1).startswith("[") else []
            cells = json.loads(prior.group(1)) if prior else []
            return {"add": [c for c in sorted(cells, key=lambda c: (c[2], c[0], c[1])) if c not in done],
                    "reason": "scripted: the prior's cells"}
        if role == "termination":
            return {"done": True, "reason": "scripted: the prior is placed"}
        if role == "removal":
            return {"remove": [], "reason": "scripted"}
        if role == "subgoal":
            self._subgoals += 1
            if self._subgoals > self.flattens:
                return {"done": True, "modifications": [], "reason": "scripted: enough"}
            return {"done": False, "reason": "scripted: flatten the bottom",
                    "modifications": [{"cluster": 0, "function": "flatten", "direction": [0, 0, 1], "weight": 0.3}]}
        if role == "rating":
            return {"rating": 3, "reason": "scripted"}
        return {}
