"""The shared ask() path: retries with the error, never raising, logging, the reply cache and replay."""

from __future__ import annotations

import json

import pytest

from pipeline.common.errors import InputError
from pipeline.llm import BACKENDS, make_backend
from pipeline.llm.base import BackendError, LLMRequest
from pipeline.roles.requests import assistance_request, planner_request, termination_request
from scripted_backend import ScriptedBackend


def test_retry_appends_the_validation_error_and_recovers():
    backend = ScriptedBackend(['{"add": "nope"}', 'fixed: {"add": [[0, 0, 0]]}'], max_retries=2)
    reply = backend.ask(planner_request("line", [], 0))
    assert reply.ok and reply.attempts == 2 and reply.value["add"] == [[0, 0, 0]]
    second = backend.seen[1]
    assert [m["role"] for m in second] == ["user", "assistant", "user"]
    assert second[1]["content"] == '{"add": "nope"}'
    assert "not valid" in second[2]["content"] and "add" in second[2]["content"]


def test_rejected_after_the_last_retry():
    backend = ScriptedBackend(["no json here"], max_retries=3)
    reply = backend.ask(planner_request("line", [], 0))
    assert not reply.ok and reply.attempts == 4 and len(reply.raw) == 4
    assert "rejected after 4 attempt(s)" in reply.reason


@pytest.mark.parametrize("exc", [BackendError("timed out"), RuntimeError("boom"), KeyError("x")])
def test_backend_exceptions_become_failed_replies(exc):
    def fail(request, messages):
        raise exc

    reply = ScriptedBackend(fail, max_retries=1).ask(assistance_request("X"))
    assert not reply.ok and reply.attempts == 2 and reply.raw == ["", ""]


def test_every_request_and_reply_is_logged():
    records = []
    backend = ScriptedBackend(['{"done": 1}', '{"done": false}'], max_retries=1)
    backend.ask(termination_request("line", [[0, 2, 0]], 3), log=records.append)
    types = [r["type"] for r in records]
    assert types == ["llm_request", "llm_reply", "llm_request", "llm_reply", "llm_result"]
    assert records[1]["valid"] is False and records[3]["valid"] is True
    assert all(r["backend"] == "scripted" and r["role"] == "termination" for r in records)
    assert not any(k in r for r in records for k in ("kind", "t", "time"))
    json.dumps(records)  # plain JSON


def test_a_failing_logger_does_not_break_ask():
    def bad_log(record):
        raise OSError("disk full")

    assert ScriptedBackend(['{"need_help": false}']).ask(assistance_request("X"), log=bad_log).ok


def test_cache_hit_skips_the_model_and_replay_reproduces(tmp_path):
    req = planner_request("a tall line", [[0, 2, 0]], 2)
    first = ScriptedBackend(['{"add": [[1, 2, 0]], "reason": "r"}'], cache_dir=str(tmp_path))
    a = first.ask(req)
    again = ScriptedBackend(["never called"], cache_dir=str(tmp_path))
    b = again.ask(req)
    assert b.cached and b.value == a.value and again.calls == 0
    replay = make_backend("replay", cache_dir=str(tmp_path))
    c = replay.ask(req)
    assert c.ok and c.value == a.value and c.raw == a.raw
    exact = make_backend("replay", cache_dir=str(tmp_path), backend="scripted", model="script")
    assert exact.ask(req).value == a.value


def test_replay_miss_fails_clearly(tmp_path):
    replay = make_backend("replay", cache_dir=str(tmp_path))
    reply = replay.ask(assistance_request("a chair"))
    assert not reply.ok and "cache miss" in reply.reason and "assistance" in reply.reason


def test_replay_needs_an_existing_folder(tmp_path):
    with pytest.raises(InputError, match="cache_dir"):
        make_backend("replay", cache_dir=str(tmp_path / "absent"))


def test_registry_names_and_errors():
    assert set(BACKENDS.names()) == {"rule", "openai", "gemini", "gguf", "replay"}
    with pytest.raises(InputError, match="Available: gemini, gguf, openai, replay, rule"):
        make_backend("gpt5")
    with pytest.raises(InputError, match="Valid: .*base_url"):
        make_backend("openai", bogus=1)


def test_gguf_without_model_file_is_input_error(tmp_path):
    with pytest.raises(InputError, match="model_path"):
        make_backend("gguf", model_path=str(tmp_path / "missing.gguf"))


def test_request_roles_are_checked():
    with pytest.raises(ValueError):
        LLMRequest("painter", "p", {}, {})


def test_rule_reasoner_says_it_is_not_an_llm():
    records = []
    rule = make_backend("rule")
    reply = rule.ask(assistance_request("pyramid"), log=records.append)
    assert reply.ok and reply.value["need_help"] is True  # a 3-layer prior
    assert make_backend("rule").ask(assistance_request("X")).value["need_help"] is False  # flat
    assert all(r["is_llm"] is False and "not an LLM" in r["reasoner"] for r in records)
    assert "not an LLM" in type(rule).__doc__


# --- a backend that was asked for and cannot answer fails the command at once ------------------------
@pytest.mark.parametrize("argv,needle", [
    (["--llm", "gemini"], "GEMINI_API_KEY"),
    (["--llm", "openai", "--llm-option", "base_url=http://127.0.0.1:9/v1"], "no LLM server answers at"),
    (["--llm", "gguf", "--llm-option", "model_path=/no/such/model.gguf"], "GGUF model file not found"),
])
@pytest.mark.parametrize("command", ["plan", "run", "trials"])
def test_an_llm_that_cannot_answer_fails_before_any_world_runs(command, argv, needle, tmp_path, monkeypatch, capsys):
    from pipeline.cli.main import main

    for k in ("GEMINI_API_KEY", "GOOGLE_API_KEY"):
        monkeypatch.delenv(k, raising=False)
    out = tmp_path / "out"
    extra = {"plan": [], "run": ["--preset", "ci", "--out", str(out)],
             "trials": ["--seeds", "0", "--out", str(out), "--no-progress"]}[command]
    assert main([command, "--prompt", "X", *argv, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not out.exists()
