"""Contract tests driven by the registries: whatever is registered (an LLM backend, a sculptor, a shape
prior) is checked here with no new test code. Worlds, presets, action-model configs, CLIP presets,
metrics and scores have theirs in test_world_contract, test_world_config, test_action_model,
test_clip_score and test_evaluation_metrics."""

from __future__ import annotations

import inspect

import pytest

from pipeline.common.errors import InputError
from pipeline.llm import BACKENDS, backend_class, make_backend
from pipeline.llm.base import LLMBackend, LLMReply
from pipeline.prior import PRIORS
from pipeline.runner.sculptors import SCULPTORS


@pytest.mark.parametrize("name", BACKENDS.names())
def test_every_llm_backend_is_a_backend_with_its_name_and_a_preflight(name):
    cls = backend_class(name)
    assert issubclass(cls, LLMBackend) and cls.name == name
    assert callable(getattr(cls, "preflight", None))
    params = inspect.signature(cls.__init__).parameters
    assert all(p.kind is not p.VAR_POSITIONAL for p in params.values())  # options are keywords
    assert all(p.default is not p.empty for n, p in params.items() if n != "self")  # each has a default


@pytest.mark.parametrize("name", BACKENDS.names())
def test_every_llm_backend_refuses_an_unknown_option(name):
    with pytest.raises(InputError, match="unknown option"):
        make_backend(name, no_such_option=1)


@pytest.mark.parametrize("name", ["rule"])
def test_backends_that_need_nothing_answer_a_request(name, tmp_path):
    from pipeline.roles.requests import assistance_request

    reply = make_backend(name).ask(assistance_request("a line"))
    assert isinstance(reply, LLMReply) and reply.ok and isinstance(reply.value, dict)


@pytest.mark.parametrize("name", SCULPTORS.names())
def test_every_sculptor_takes_the_trial_and_reports_steps(name):
    params = list(inspect.signature(SCULPTORS.get(name)).parameters)
    assert params[:3] == ["cfg", "writer", "timings"] and "on_step" in params


@pytest.mark.parametrize("name", PRIORS.names())
def test_every_prior_is_made_by_name_or_says_what_it_needs(name):
    try:
        prior = PRIORS.create(name)
    except (ImportError, InputError) as e:  # Point-E without its package or weights: a clear reason
        assert str(e)
        return
    assert callable(prior) and getattr(prior, "name", name) == name


def test_a_new_llm_backend_is_one_class_and_its_registration(monkeypatch, tmp_path):
    """A toy transport that answers every request with a fixed JSON: registered in one line, it is made,
    checked for options and pre-flighted like the built-in ones, and its replies are validated."""
    import json

    from pipeline.llm import preflight
    from pipeline.roles.requests import assistance_request

    class EchoBackend(LLMBackend):
        name = "echo"

        def __init__(self, reply: str = "{}", max_retries: int = 2, cache_dir: str | None = None):
            super().__init__("echo-1", max_retries=max_retries, cache_dir=cache_dir)
            self.reply = reply

        def _complete(self, messages, request):
            return self.reply

    monkeypatch.setattr(BACKENDS, "_items", dict(BACKENDS._items))
    BACKENDS.register("echo")(lambda: EchoBackend)
    good = json.dumps(make_backend("rule").ask(assistance_request("a line")).value)
    reply = make_backend("echo", reply=good).ask(assistance_request("a line"))
    assert reply.ok and isinstance(reply.value, dict)
    bad = make_backend("echo", reply="not json", max_retries=0).ask(assistance_request("a line"))
    assert not bad.ok
    with pytest.raises(InputError, match="unknown option"):
        make_backend("echo", temperature=0.3)
    preflight("echo")  # the base class's pre-flight: nothing to check
    test_every_llm_backend_is_a_backend_with_its_name_and_a_preflight("echo")  # and the contract holds
