"""The LLM rating of the final clusters: validation of the reply, failures recorded, never raised."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation.llm_rating import LLMRatingConfig, make_rating_backend, rate_clusters, valid_rating

llm_base = pytest.importorskip("pipeline.llm.base", reason="pipeline.llm is not in this checkout")


class ScriptedBackend:
    """A tiny backend with the pipeline.llm interface that returns a fixed value (for tests)."""

    def __init__(self, value, ok=True, reason=None, raises=None):
        self.value, self.ok, self.reason, self.raises = value, ok, reason, raises
        self.requests = []

    def ask(self, request, log=None):
        self.requests.append(request)
        if self.raises:
            raise self.raises
        if log:
            log({"type": "llm_reply", "role": request.role, "raw": str(self.value)})
        return llm_base.LLMReply(ok=self.ok, value=self.value, raw=[str(self.value)], attempts=2, reason=self.reason)


@pytest.fixture
def clusters(rng):
    return rng.uniform(-0.03, 0.03, size=(10, 50, 3)).astype(np.float32)


def test_score_llm_rating_valid_values():
    assert [valid_rating(v) for v in (1, 5, 3.0, np.int64(4))] == [1, 5, 3, 4]
    assert [valid_rating(v) for v in (0, 6, 2.5, True, "3", None)] == [None] * 6


def test_score_llm_rating_asks_the_rating_role_and_keeps_the_exchange(clusters):
    backend = ScriptedBackend({"rating": 4, "reason": "tall and round"})
    r = rate_clusters("column", clusters, backend, "scripted")
    assert (r.available, r.rating, r.reason, r.attempts) == (True, 4, "tall and round", 2)
    req = backend.requests[0]
    assert req.role == "rating" and "column" in req.prompt
    ex = r.to_json()["exchanges"][0]
    assert ex["prompt"] == req.prompt and ex["raw"] and ex["log"][0]["type"] == "llm_reply"


@pytest.mark.parametrize("backend,why", [
    (ScriptedBackend({"rating": 7, "reason": "x"}), "not an integer 1..5"),
    (ScriptedBackend({"rating": True, "reason": "x"}), "not an integer 1..5"),
    (ScriptedBackend(None, ok=False, reason="reply was not JSON"), "reply was not JSON"),
    (ScriptedBackend(None, raises=TimeoutError("slow")), "TimeoutError"),
])
def test_score_llm_rating_bad_replies_are_recorded_not_raised(clusters, backend, why):
    r = rate_clusters("column", clusters, backend, "scripted")
    assert not r.available and r.rating is None and why in r.reason


def test_score_llm_rating_without_clusters_or_with_wrong_shape(clusters):
    backend = ScriptedBackend({"rating": 3, "reason": ""})
    assert "no clusters" in rate_clusters("x", None, backend, "s").reason
    assert "(10, 50, 3)" in rate_clusters("x", clusters[:5], backend, "s").reason
    assert backend.requests == []


def test_score_llm_rating_rule_backend_end_to_end(clusters):
    backend, reason = make_rating_backend(LLMRatingConfig("rule"))
    assert reason is None
    r = rate_clusters("column", clusters, backend, "rule")
    assert r.available and r.rating in (1, 2, 3, 4, 5)


def test_score_llm_rating_unknown_backend_is_input_error():
    from pipeline.common.errors import InputError

    with pytest.raises(InputError, match="rule"):
        make_rating_backend(LLMRatingConfig("no-such-backend"))
