"""Reply parsing on recorded replies (tests/data/llm_replies/), clean and broken, through ask()."""

from __future__ import annotations

import json

import pytest

from pipeline.llm.base import LLMRequest
from pipeline.llm.extract import extract_json
from pipeline.roles import schemas
from repo_paths import TESTS_DATA
from scripted_backend import ScriptedBackend

DATA = TESTS_DATA / "llm_replies"
RECORDED = sorted(p for p in DATA.glob("*.json") if "raw" in json.loads(p.read_text()))


def _request(role: str) -> LLMRequest:
    return LLMRequest(role, f"test prompt for {role}", schemas.SCHEMAS[role], {"shape_prompt": "line"})


def test_recorded_replies_exist():
    assert len(RECORDED) >= 25
    roles = {json.loads(p.read_text())["role"] for p in RECORDED}
    assert roles == set(schemas.SCHEMAS)


@pytest.mark.parametrize("path", RECORDED, ids=lambda p: p.stem)
def test_recorded_reply(path):
    case = json.loads(path.read_text())
    backend = ScriptedBackend([case["raw"]], max_retries=0)
    reply = backend.ask(_request(case["role"]))
    assert reply.ok is case["expect_ok"], reply.reason
    assert reply.raw == [case["raw"]]
    if case["expect_ok"]:
        for key, value in case["expect"].items():
            assert reply.value[key] == value
    else:
        assert reply.value is None and reply.reason and "rejected after 1 attempt" in reply.reason


def test_extract_prefers_the_object_over_prose_braces():
    text = 'Cells {like this} are nice. {"add": [[0, 0, 0]]} trailing } junk'
    assert extract_json(text) == {"add": [[0, 0, 0]]}


def test_extract_rejects_deep_nesting_without_crashing():
    with pytest.raises(ValueError):
        extract_json("[" * 100000 + "]" * 100000)


def test_out_of_grid_error_names_the_cell():
    backend = ScriptedBackend(['{"add": [[9, 0, 0]]}'], max_retries=0)
    reply = backend.ask(_request("planner"))
    assert not reply.ok and "add/0" in reply.reason
