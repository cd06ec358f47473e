"""Shared fixtures. Tests run offline and deterministically; slow ones are marked `slow`."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

# Shared test helpers (fake servers, scripted backends, synthetic inputs, repo_paths) live in tests/helpers/
# and are imported by bare name from test files at any depth under tests/. The repository root goes on the
# path too: pytest puts tests/ there (for this file), and tests/pipeline/, tests/analysis/, ... mirror the
# packages' names without an __init__.py, so with only the editable install to find the real packages
# (a bare `pytest`, or a run from another folder) `import pipeline` would find tests/pipeline/ instead.
_TESTS = Path(__file__).resolve().parent
for _path in (_TESTS.parent, _TESTS / "helpers"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from repo_paths import TESTS_DATA  # noqa: E402

# Never reach for a model hub from a test.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory) -> str:
    """A tiny grasp-model checkpoint trained on the committed sample (tests/data/action_sample, debug
    scale, random quality), for trials whose refinement may need a grasp model."""
    import torch

    from pipeline.action_model.train import ActionConfig, train_actions

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("ckpt") / "run"
    sample = str(TESTS_DATA / "action_sample")
    return str(train_actions(ActionConfig(data=sample, mode="end_to_end", pretrained=""), out, debug=True,
                             progress=False))


@pytest.fixture(scope="session")
def press_checkpoint(tmp_path_factory) -> str:
    """A tiny press-model checkpoint trained on the press tuples of the committed mixed sample
    (tests/data/action_mix_sample, debug scale, random quality)."""
    import torch

    from pipeline.action_model.train import ActionConfig, train_actions

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("press_ckpt") / "run"
    sample = str(TESTS_DATA / "action_mix_sample")
    return str(train_actions(ActionConfig(data=sample, mode="end_to_end", pretrained="", primitive="press"), out,
                             debug=True, progress=False))


@pytest.fixture
def script_subgoals(monkeypatch):
    """Install a trial reasoner that plans by the rules and answers the sub-goal role with a fixed reply
    (None: a backend failure); ``install(reply, retries=2)`` returns the list of reasoners made, each
    keeping the sub-goal requests it was sent (``.requests``)."""
    from pipeline.llm.base import BackendError
    from pipeline.reasoner.rule import RuleReasoner
    from pipeline.runner import pipeline_sculptor

    class ScriptedSubgoals(RuleReasoner):
        def __init__(self, reply, **kw):
            super().__init__(**kw)
            self.reply, self.requests = reply, []

        def _complete(self, messages, request):
            if request.role != "subgoal":
                return super()._complete(messages, request)
            self.requests.append(request)
            if self.reply is None:
                raise BackendError("scripted outage: the server does not answer")
            return self.reply

    made = []

    def install(reply, retries: int = 2) -> list:
        def make(cfg, writer):
            made.append(ScriptedSubgoals(reply, prior=cfg.prior, seed=cfg.seed, max_retries=retries,
                                         cache_dir=str(writer.root / "llm_cache")))
            return made[-1]

        monkeypatch.setattr(pipeline_sculptor, "make_backend_for", make)
        return made

    return install
