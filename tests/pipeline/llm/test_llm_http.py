"""The OpenAI-compatible and Gemini clients against a tiny local HTTP server replaying recorded
replies (127.0.0.1, a thread, stopped at the end of each test): mapping, timeouts, HTTP errors."""

from __future__ import annotations

import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from pipeline.llm import make_backend
from pipeline.roles.requests import planner_request, termination_request
from repo_paths import TESTS_DATA

DATA = TESTS_DATA / "llm_replies"


class Replayer:
    """Serves queued (status, body, delay) responses in order and records every request."""

    def __init__(self):
        self.queue: list[tuple[int, object, float]] = []
        self.requests: list[dict] = []
        self.probes: list[str] = []  # paths of requests that were not chat completions
        replayer = self

        class Handler(BaseHTTPRequestHandler):
            def _not_found(self):
                data = b'{"error": "not found"}'
                self.send_response(404)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):  # the backends' context probes (/props, /v1/models): a server without them
                replayer.probes.append(self.path)
                self._not_found()

            def do_POST(self):
                n = int(self.headers.get("Content-Length") or 0)
                body = json.loads(self.rfile.read(n) or b"{}")
                if not self.path.endswith(("/chat/completions", ":generateContent")):  # Ollama's /api/show, /tokenize
                    replayer.probes.append(self.path)
                    return self._not_found()
                replayer.requests.append({"path": self.path, "headers": {k.lower(): v for k, v in self.headers.items()}, "body": body})
                status, payload, delay = replayer.queue.pop(0) if replayer.queue else (500, {"error": "empty"}, 0)
                if delay:
                    time.sleep(delay)
                data = payload.encode() if isinstance(payload, str) else json.dumps(payload).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"


@pytest.fixture
def server():
    s = Replayer()
    s.thread.start()
    yield s
    s.server.shutdown()
    s.server.server_close()
    s.thread.join(timeout=5)


def _openai_envelope(content: str) -> dict:
    return {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}],
            "usage": {"completion_tokens": 5}}


def test_openai_request_mapping_and_recorded_reply(server, monkeypatch):
    monkeypatch.setenv("TEST_LLM_KEY", "sk-local")
    server.queue.append((200, json.loads((DATA / "openai_envelope_planner.json").read_text()), 0))
    b = make_backend("openai", base_url=server.url + "/v1", model="smollm2", api_key_env="TEST_LLM_KEY")
    req = planner_request("column", [], 0)
    reply = b.ask(req)
    assert reply.ok and reply.value["add"] == [[2, 2, 0]]
    sent = server.requests[0]
    assert sent["path"] == "/v1/chat/completions"
    assert sent["headers"]["authorization"] == "Bearer sk-local"
    assert sent["body"]["model"] == "smollm2"
    assert sent["body"]["messages"] == [{"role": "user", "content": req.prompt}]
    fmt = sent["body"]["response_format"]
    assert fmt["type"] == "json_object" and fmt["schema"]["required"] == ["add"]
    add = fmt["schema"]["properties"]["add"]  # the grammar-friendly copy
    assert add["maxItems"] == 16 and add["items"]["maxItems"] == 3
    assert add["items"]["items"] == {"enum": [0, 1, 2, 3, 4]}
    assert "maxLength" not in fmt["schema"]["properties"]["reason"]
    assert b.tokens_out == 17


def test_openai_retries_after_500_and_invalid_reply(server):
    server.queue += [(500, {"error": "overloaded"}, 0), (200, _openai_envelope("no json"), 0),
                     (200, _openai_envelope('{"done": true}'), 0)]
    b = make_backend("openai", base_url=server.url + "/v1", max_retries=2)
    reply = b.ask(termination_request("line", [], 0))
    assert reply.ok and reply.attempts == 3 and reply.value["done"] is True
    # the invalid reply and the error went back to the model on the last try
    msgs = server.requests[2]["body"]["messages"]
    assert msgs[1] == {"role": "assistant", "content": "no json"} and "not valid" in msgs[2]["content"]


def test_openai_500_every_time_is_a_failed_reply(server):
    server.queue += [(500, {"error": "x"}, 0)] * 2
    reply = make_backend("openai", base_url=server.url + "/v1", max_retries=1).ask(termination_request("X", [], 0))
    assert not reply.ok and "HTTP 500" in reply.reason


def test_openai_timeout_is_a_failed_reply(server):
    server.queue.append((200, _openai_envelope('{"done": true}'), 1.0))
    b = make_backend("openai", base_url=server.url + "/v1", timeout=0.2, max_retries=0)
    t0 = time.perf_counter()
    reply = b.ask(termination_request("X", [], 0))
    assert not reply.ok and "timed out" in reply.reason
    assert time.perf_counter() - t0 < 0.9


def test_openai_connection_refused_is_a_failed_reply():
    b = make_backend("openai", base_url="http://127.0.0.1:9/v1", timeout=1.0, max_retries=0)
    reply = b.ask(termination_request("X", [], 0))
    assert not reply.ok and "backend error" in reply.reason


def test_openai_bad_envelope_is_a_failed_reply(server):
    server.queue += [(200, {"unexpected": True}, 0), (200, "not json at all", 0)]
    b = make_backend("openai", base_url=server.url + "/v1", max_retries=1)
    reply = b.ask(termination_request("X", [], 0))
    assert not reply.ok and "not JSON" in reply.reason


def test_gemini_request_mapping(server, monkeypatch):
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    monkeypatch.setenv("GOOGLE_API_KEY", "g-key")
    server.queue += [(200, {"candidates": [{"content": {"parts": [{"text": "oops"}]}}]}, 0),
                     (200, json.loads((DATA / "gemini_envelope_rating.json").read_text()), 0)]
    from pipeline.llm.base import LLMRequest
    from pipeline.roles import schemas
    req = LLMRequest("rating", "rate it", schemas.RATING, {})
    b = make_backend("gemini", base_url=server.url + "/v1beta", model="gemini-1.5-pro", max_retries=1)
    reply = b.ask(req)
    assert reply.ok and reply.value == {"rating": 5, "reason": "a clear X"}
    first, second = server.requests
    assert first["path"] == "/v1beta/models/gemini-1.5-pro:generateContent"
    assert first["headers"]["x-goog-api-key"] == "g-key"
    assert first["body"]["contents"] == [{"role": "user", "parts": [{"text": "rate it"}]}]
    assert first["body"]["generationConfig"]["responseMimeType"] == "application/json"
    assert [c["role"] for c in second["body"]["contents"]] == ["user", "model", "user"]
    assert b.tokens_out == 12


def test_gemini_blocked_and_missing_key(server, monkeypatch):
    monkeypatch.setenv("GEMINI_API_KEY", "k")
    server.queue.append((200, json.loads((DATA / "gemini_envelope_blocked.json").read_text()), 0))
    b = make_backend("gemini", base_url=server.url, max_retries=0)
    reply = b.ask(termination_request("X", [], 0))
    assert not reply.ok and "SAFETY" in reply.reason
    monkeypatch.delenv("GEMINI_API_KEY")
    monkeypatch.delenv("GOOGLE_API_KEY", raising=False)
    reply = b.ask(termination_request("X", [], 0))
    assert not reply.ok and "GEMINI_API_KEY" in reply.reason
