"""The sub-goal prompt fits the model it is sent to: token counts, the clusters' text forms, the choice of
form by the backend's context, requests never sent past a known context, the context read from the
server (llama.cpp /props, vLLM, Ollama) or learnt from its error, and a whole ci trial of 'X' against a
fake server that enforces a 2048-token context (4096, 8192 and the error-learning server in the slow suite)."""

from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from fake_llm_server import FakeLLMServer, chat_tokens
from repo_paths import TESTS_DATA

# The reference token counts and the script that made them (tests/data/llm_token_counts/make.py).
TOKEN_COUNTS = TESTS_DATA / "llm_token_counts"
sys.path.insert(0, str(TOKEN_COUNTS))

from make import prompts, synthetic_clusters  # noqa: E402

from pipeline.llm import make_backend  # noqa: E402
from pipeline.llm.base import LLMBackend  # noqa: E402
from pipeline.llm.grammar import grammar_schema  # noqa: E402
from pipeline.llm.tokens import context_from_error, estimate_tokens  # noqa: E402
from pipeline.perception.text import clusters_summary_text, text_to_clusters  # noqa: E402
from pipeline.roles.forms import CLUSTER_FORMS, PromptDoesNotFit, ask_fitted, cluster_form, fit_request  # noqa: E402
from pipeline.roles.requests import planner_request, subgoal_request  # noqa: E402
from pipeline.roles.schemas import SUBGOAL  # noqa: E402

REFERENCE = json.loads((TOKEN_COUNTS / "reference.json").read_text())
FORM_NAMES = [f.name for f in CLUSTER_FORMS]


class Echo(LLMBackend):
    """A backend with a given context that answers every request with ``reply`` (or the queue's next)."""

    name = "echo"

    def __init__(self, replies, context=None, max_tokens=1024, max_retries=2):
        super().__init__("echo", max_retries=max_retries, context=context)
        self.replies = list(replies)
        self.max_tokens = max_tokens
        self.sent: list[tuple[list[dict], int | None]] = []

    def _complete(self, messages, request, max_tokens=None):
        self.sent.append((messages, max_tokens))
        return self.replies.pop(0) if len(self.replies) > 1 else self.replies[0]


# --- counting --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(REFERENCE["prompts"]))
def test_the_estimate_bounds_smollm2s_count_from_above_within_30_percent(name):
    prompt = prompts()[name]
    ref = REFERENCE["prompts"][name]
    assert hashlib.sha256(prompt.encode()).hexdigest() == ref["sha256"], (
        f"the {name} prompt changed: regenerate the reference with `{REFERENCE['command']}`")
    est, real = estimate_tokens(prompt), ref["smollm2_tokens"]
    assert real <= est <= 1.3 * real, (name, est, real)


def test_the_estimate_bounds_the_fake_servers_tokenizer_too():
    from pipeline.llm.tokens import messages_text_tokens

    for prompt in prompts().values():  # else the error-learning trial below would be refused a second time
        msgs = [{"role": "user", "content": prompt}]
        assert chat_tokens(msgs) <= messages_text_tokens(msgs, estimate_tokens)


def test_context_is_read_from_the_servers_too_long_errors():
    assert context_from_error("HTTP 400: This model's maximum context length is 2048 tokens. However, you "
                              "requested 11275 tokens (10251 in the messages, 1024 in the completion).") == 2048
    assert context_from_error("the request exceeds the available context size, try increasing it (4096)") == 4096
    assert context_from_error("HTTP 500: internal error") is None


# --- forms -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("form", FORM_NAMES)
def test_every_form_keeps_the_ten_clusters_in_order(form):
    c = synthetic_clusters()
    text = cluster_form(form).text(c)
    lines = [ln for ln in text.splitlines() if ln.startswith("cluster ")]
    assert [int(re.match(r"cluster (\d+):", ln).group(1)) for ln in lines] == list(range(10))
    f = cluster_form(form)
    if f.points is not None:  # the first points of each cluster, to the form's precision
        back = text_to_clusters(text)
        assert back.shape == (10, min(f.points, 50), 3)
        tol = 0.5e-3 if f.decimals == 0 else 0.05e-3
        assert np.abs(back - c[:, : f.points]).max() <= tol + 1e-12


def test_the_summary_gives_each_clusters_centroid_extent_and_axis():
    c = synthetic_clusters()
    c[3] = np.stack([np.linspace(-0.02, 0.02, 50), np.zeros(50), np.full(50, 0.01)], axis=1)  # a bar along x
    line = clusters_summary_text(c).splitlines()[4]
    assert line.startswith("cluster 3: centroid (0, 0, 10), x -20 to 20, y 0 to 0, z 10 to 10")
    assert "axis (1.00, 0.00, 0.00) length 40" in line


def test_an_unknown_form_is_an_input_error_listing_the_forms():
    with pytest.raises(Exception, match="points-25-mm"):
        cluster_form("tiny")


# --- fitting ---------------------------------------------------------------------------------------
def _fit(context):
    c = synthetic_clusters()
    return fit_request(lambda f: subgoal_request("X", c, form=f), Echo(["{}"], context=context), 512)


def test_the_paper_form_is_kept_where_the_context_is_unknown_or_large():
    assert _fit(None).form == "paper" and _fit(None).prompt_tokens is None
    assert _fit(1_048_576).form == "paper"


def test_smaller_contexts_get_more_compact_forms_that_fit():
    got = {n: _fit(n) for n in (2048, 4096, 8192, 16384)}
    order = [FORM_NAMES.index(got[n].form) for n in sorted(got)]
    assert order == sorted(order, reverse=True) and order[0] > order[-1]  # larger context: a faithful form
    for n, fitted in got.items():
        assert fitted.prompt_tokens + 512 <= n and fitted.context_tokens == n and fitted.token_count == "estimate"
    assert got[16384].form == "paper"


def test_a_context_too_small_for_the_summary_fails_before_the_call_naming_the_budget():
    b = Echo(["{}"], context=900)
    with pytest.raises(PromptDoesNotFit, match="900-token context"):
        fit_request(lambda f: subgoal_request("X", synthetic_clusters(), form=f), b, 512)
    assert b.calls == 0


def test_a_request_the_known_context_cannot_hold_is_never_sent():
    b = Echo(['{"add": []}'], context=300)
    reply = b.ask(planner_request("line", [], 0))
    assert not reply.ok and reply.not_sent and b.calls == 0 and b.sent == []
    assert "300-token context" in reply.reason and "not sent" in reply.reason


def test_max_tokens_is_cut_to_the_room_left():
    b = Echo(['{"add": []}'], context=2000, max_tokens=1024)
    assert b.ask(planner_request("line", [], 0)).ok
    (msgs, cap), = b.sent
    n, _ = b.count_tokens(msgs)
    assert cap == min(1024, 2000 - n) and n + cap <= 2000


def test_a_retry_that_does_not_fit_with_the_previous_reply_is_sent_without_it():
    long_bad = "x" * 3000  # not JSON, and long: the full retry would not fit
    c = synthetic_clusters()
    request = subgoal_request("X", c, form="summary")
    n = Echo(["{}"], context=10**6).count_tokens([{"role": "user", "content": request.prompt}])[0]
    ok = json.dumps({"done": True, "modifications": [], "reason": "fine"})
    b = Echo([long_bad, ok], context=n + 300, max_tokens=256)
    reply = b.ask(request)
    assert reply.ok and reply.attempts == 2
    retry_msgs, cap = b.sent[1]
    assert len(retry_msgs) == 1 and "previous reply was not valid" in retry_msgs[0]["content"]
    assert b.count_tokens(retry_msgs)[0] + cap <= n + 300


def test_grammar_turns_the_weight_range_into_tenths():
    w = grammar_schema(SUBGOAL)["properties"]["modifications"]["items"]["properties"]["weight"]
    assert w == {"enum": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]}


# --- the context from the server ---------------------------------------------------------------------
@pytest.fixture
def fake():
    servers = []

    def make(**kw):
        servers.append(FakeLLMServer(**kw))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def test_the_context_comes_from_llama_cpps_props_and_counts_from_its_tokenizer(fake):
    srv = fake(n_ctx=3000)
    b = make_backend("openai", base_url=srv.url, model="m")
    assert b.context_budget().tokens == 3000 and "/props" in b.context_budget().source
    n, how = b.count_tokens([{"role": "user", "content": "point at (1.5, -2, 3)"}])
    assert how == "tokenizer"


def test_the_context_option_wins_over_the_server(fake):
    srv = fake(n_ctx=3000)
    b = make_backend("openai", base_url=srv.url, model="m", context=2500)
    assert b.context_budget().tokens == 2500 and b.context_budget().source == "option context"


def test_vllm_and_ollama_contexts_are_read(monkeypatch):
    from pipeline.llm import openai_compat

    def fake_get(url, headers=None, timeout=5.0):
        if url.endswith("/v1/models"):
            return {"data": [{"id": "other", "max_model_len": 1}, {"id": "m", "max_model_len": 8192}]}
        raise openai_compat.BackendError("HTTP 404")

    monkeypatch.setattr(openai_compat, "get_json", fake_get)
    assert make_backend("openai", base_url="http://h/v1", model="m").context_budget().tokens == 8192

    shows = iter([{"parameters": "stop <|im_end|>\nnum_ctx 6144", "modelfile": "..."}, {"modelfile": "FROM x"}])
    monkeypatch.setattr(openai_compat, "get_json", lambda *a, **k: (_ for _ in ()).throw(openai_compat.BackendError("404")))
    monkeypatch.setattr(openai_compat, "post_json", lambda url, body, headers=None, timeout=0: next(shows))
    assert make_backend("openai", base_url="http://h/v1", model="m").context_budget().tokens == 6144
    default = make_backend("openai", base_url="http://h/v1", model="m").context_budget()
    assert default.tokens == openai_compat.OLLAMA_DEFAULT_CONTEXT and "default" in default.source


def test_gemini_contexts_are_the_published_limits(monkeypatch):
    for k in ("GEMINI_API_KEY", "GOOGLE_API_KEY"):
        monkeypatch.delenv(k, raising=False)
    assert make_backend("gemini").context_budget().tokens > 10**6
    assert make_backend("gemini", model="gemini-1.5-pro-002").context_budget().tokens > 2 * 10**6


def test_a_server_that_hides_its_context_is_learnt_from_its_error_and_the_prompt_refit(fake):
    srv = fake(n_ctx=2048, props=False, tokenize=False)
    b = make_backend("openai", base_url=srv.url, model="m", max_retries=1)
    c = synthetic_clusters()
    reply, fitted = ask_fitted(lambda f: subgoal_request("X", c, form=f), b, 512)
    assert reply.ok, reply.reason
    assert [s.accepted for s in srv.seen] == [False, True]  # the paper form once, then a form that fits
    assert fitted.form != "paper" and fitted.context_tokens == 2048 and "error" in fitted.context_source
    assert srv.seen[1].prompt_tokens + srv.seen[1].max_tokens <= 2048


def test_a_retry_against_the_fake_server_stays_in_the_context(fake):
    srv = fake(n_ctx=2048, invalid_first=True)
    b = make_backend("openai", base_url=srv.url, model="m")
    reply, fitted = ask_fitted(lambda f: subgoal_request("X", synthetic_clusters(), form=f), b, 512)
    assert reply.ok and reply.attempts == 2 and all(s.accepted for s in srv.seen)


# --- a whole ci trial against a 2048-token server ---------------------------------------------------
def _trial_against(srv, out: Path, checkpoint: str) -> dict:
    from pipeline.runner import TrialConfig
    from pipeline.runner.trial import run_trial

    cfg = TrialConfig(prompt="X", seed=0, preset="ci", source="pipeline", llm="openai",
                      llm_options={"base_url": srv.url, "model": "fake"}, max_refine_steps=2,
                      render_cameras=("iso",), action_model=checkpoint)
    return run_trial(cfg, out)


def _check_trial(srv, out: Path, n_ctx: int, learnt: bool) -> list[str]:
    from pipeline.trial import TrialReader

    r = TrialReader(out)
    assert r.meta["status"] == "done", r.meta.get("reason")
    refine = [s for s in r.steps() if s.action["kind"] != "place"]
    assert len(refine) == 2 and all(s.action["kind"] == "press" for s in refine)
    forms = [s.action["subgoal"]["prompt"]["form"] for s in refine]
    for s in refine:
        p = s.action["subgoal"]["prompt"]
        assert p["context_tokens"] == n_ctx and p["prompt_tokens"] + p["reply_tokens"] <= n_ctx
    rejected = [s for s in srv.seen if not s.accepted]
    assert len(rejected) == (1 if learnt else 0)  # a known context is never exceeded
    assert all(s.clusters_lines == 10 for s in srv.seen if s.role == "subgoal")
    sent = [e for e in r.events() if e["kind"] == "llm" and e.get("type") == "llm_request" and e["role"] == "subgoal"]
    assert sent and all("prompt_tokens" in e and "context_tokens" in e for e in sent)
    return forms


@pytest.fixture(scope="module")
def trial_2048(tmp_path_factory, checkpoint):
    srv = FakeLLMServer(n_ctx=2048)
    out = tmp_path_factory.mktemp("ctx2048") / "x"
    try:
        _trial_against(srv, out, checkpoint)
        yield srv, out
    finally:
        srv.close()


def test_a_ci_trial_of_x_completes_against_a_2048_token_server(trial_2048):
    srv, out = trial_2048
    forms = _check_trial(srv, out, 2048, learnt=False)
    assert all(f in ("points-6-mm", "summary", "points-12-mm") for f in forms)


@pytest.mark.slow
@pytest.mark.parametrize("n_ctx,props", [(4096, True), (8192, True), (2048, False), (1_048_576, True)])
def test_a_ci_trial_of_x_completes_against_other_contexts(fake, tmp_path, checkpoint, n_ctx, props):
    srv = fake(n_ctx=n_ctx, props=props, tokenize=props)
    _trial_against(srv, tmp_path / "x", checkpoint)
    forms = _check_trial(srv, tmp_path / "x", n_ctx, learnt=not props)
    if n_ctx >= 32768:
        assert forms == ["paper", "paper"]  # Gemini-size contexts keep the paper's form
    else:
        assert "paper" not in forms


def test_a_trial_recorded_in_a_compact_form_replays_in_that_form(trial_2048):
    from pipeline.roles.forms import fit_request
    from pipeline.trial import TrialReader

    _, out = trial_2048
    steps = TrialReader(out).steps()
    first = next(i for i, s in enumerate(steps) if s.action["kind"] != "place")
    step = steps[first]
    clusters_llm = steps[first - 1].clusters()["clusters_llm"]  # what the reasoner saw before the first press
    replay = make_backend("replay", cache_dir=str(out / "llm_cache"))
    fitted = fit_request(lambda f: subgoal_request("X", clusters_llm, form=f), replay, 512)
    assert fitted.form == step.action["subgoal"]["prompt"]["form"] and fitted.token_count == "recorded"
    assert replay.ask(fitted.request).ok
