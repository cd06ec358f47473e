"""The sculptor registry: run_trial hands a trial to the sculptor its source names, an unknown source is
refused with the registered names, and the sculptors share pipeline.runner.stages without importing
pipeline.runner.trial (no import circle)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline.common.errors import InputError
from pipeline.runner import TrialConfig
from pipeline.runner.sculptors import SCULPTORS
from pipeline.runner.stages import TrialFailed
from pipeline.runner.steps import Timings
from pipeline.runner.trial import run_trial
from pipeline.trial import TrialReader


def test_the_registry_holds_the_pipeline_and_the_oracle():
    assert SCULPTORS.names() == ["oracle", "pipeline"]
    assert "pipeline" in SCULPTORS and "oracle" in SCULPTORS


def test_an_unknown_source_is_an_input_error_naming_the_registered_sculptors():
    with pytest.raises(InputError) as e:
        TrialConfig(prompt="line", source="human").validate()
    msg = str(e.value)
    assert e.value.field == "source" and "'human'" in msg
    assert "oracle" in msg and "pipeline" in msg


def test_run_trial_calls_the_sculptor_registered_for_its_source(tmp_path, monkeypatch):
    calls = []

    def toy(cfg, writer, timings, on_step=None):
        calls.append((cfg.source, writer.root, type(timings), on_step))
        writer.event("toy", note="sculpted by the toy")

    monkeypatch.setitem(SCULPTORS._items, "toy", toy)
    meta = run_trial(TrialConfig(prompt="line", preset="ci", source="toy"), tmp_path / "t")
    assert calls == [("toy", tmp_path / "t", Timings, None)]
    assert meta["status"] == "done" and meta["source"] == "toy"
    assert any(e["kind"] == "toy" for e in TrialReader(tmp_path / "t").events())


def test_a_registered_sculptor_that_cannot_go_on_fails_its_trial_with_the_reason(tmp_path, monkeypatch):
    def stuck(cfg, writer, timings, on_step=None):
        raise TrialFailed("the toy has no clay")

    monkeypatch.setitem(SCULPTORS._items, "stuck", stuck)
    meta = run_trial(TrialConfig(prompt="line", preset="ci", source="stuck"), tmp_path / "t")
    assert meta["status"] == "failed" and meta["reason"] == "the toy has no clay"


@pytest.mark.parametrize("source, module, name", [("pipeline", "pipeline_sculptor", "sculpt_pipeline"),
                                                  ("oracle", "oracle", "sculpt_oracle")])
def test_the_built_in_sources_reach_their_sculptor_at_call_time(tmp_path, monkeypatch, source, module, name):
    import importlib

    called = []
    monkeypatch.setattr(importlib.import_module(f"pipeline.runner.{module}"), name,
                        lambda cfg, writer, timings, on_step=None: called.append(cfg.source))
    meta = run_trial(TrialConfig(prompt="line", preset="ci", source=source, max_refine_steps=0), tmp_path / "t")
    assert called == [source] and meta["status"] == "done"


def test_the_old_names_stay_importable_from_the_trial_module():
    from pipeline.runner import stages, trial

    for name in ("TrialFailed", "Decision", "coarse_stage", "refine_stage", "make_world"):
        assert getattr(trial, name) is getattr(stages, name)


@pytest.mark.parametrize("module", ["oracle", "stages", "pipeline_sculptor", "sculptors", "config"])
def test_a_sculptor_module_does_not_import_the_trial_runner(module):
    """Each module imports in a fresh interpreter without pipeline.runner.trial (nothing imports upward);
    the registry and the config load no sculptor until one is called."""
    code = (f"import sys, pipeline.runner.{module}; "
            "assert 'pipeline.runner.trial' not in sys.modules, 'pipeline.runner.trial was imported'; "
            f"lazy = {module!r} in ('sculptors', 'config'); "
            "loaded = [m for m in ('pipeline.runner.oracle', 'pipeline.runner.pipeline_sculptor') if m in sys.modules]; "
            "assert not (lazy and loaded), loaded")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]


@pytest.mark.parametrize("module", ["oracle", "stages", "pipeline_sculptor", "sculptors", "config", "steps", "goal"])
def test_no_sculptor_module_imports_the_trial_runner_even_inside_a_function(module):
    """The subprocess test above sees module-level imports only; the old circle was an import inside
    sculpt_oracle, so every import statement of the module is read here."""
    import ast
    from pathlib import Path

    import pipeline.runner

    path = Path(pipeline.runner.__file__).parent / f"{module}.py"
    upward = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            target = ("." * node.level) + (node.module or "")
            names = [a.name for a in node.names]
            if target in (".trial", "pipeline.runner.trial") or (target in (".", "pipeline.runner") and "trial" in names):
                upward.append(f"line {node.lineno}: from {target} import {', '.join(names)}")
        elif isinstance(node, ast.Import) and any(a.name == "pipeline.runner.trial" for a in node.names):
            upward.append(f"line {node.lineno}: import pipeline.runner.trial")
    assert not upward, f"{path.name} imports the trial runner: {upward}"


def test_sculptor_traits_are_the_one_table_of_who_reads_what(monkeypatch):
    from pipeline.runner.batch import BatchConfig, TrialSpec
    from pipeline.runner.sculptors import SculptorTraits, register_sculptor, traits, unused_fields
    from pipeline.runner.trial import needs_template

    assert "oracle_presses" in unused_fields("pipeline") and "llm" in unused_fields("oracle")
    assert traits("pipeline").uses_llm and not traits("oracle").uses_llm
    monkeypatch.setattr(SCULPTORS, "_items", dict(SCULPTORS._items))

    @register_sculptor("toy", SculptorTraits(own_fields=("step_px",), plans_from_prior=lambda cfg: True))
    def toy(cfg, writer, timings, on_step=None):
        return None

    assert "step_px" in unused_fields("pipeline") and "step_px" not in unused_fields("toy")
    assert needs_template(TrialConfig(prompt="line", source="toy"))
    template = TrialConfig(step_px=128, oracle_presses=3, llm="openai")
    batch = BatchConfig(trials=[TrialSpec("line", 0, "toy"), TrialSpec("line", 0, "oracle")], trial=template)
    toy_cfg, oracle_cfg = (batch.trial_config(s) for s in batch.trials)
    assert toy_cfg.step_px == 128 and toy_cfg.llm == TrialConfig().llm and toy_cfg.oracle_presses == 8
    assert oracle_cfg.step_px == TrialConfig().step_px and oracle_cfg.oracle_presses == 3


def test_a_stored_oracle_trial_that_differs_only_in_pipeline_fields_is_the_same_trial():
    import json
    from dataclasses import asdict

    # as trial.json holds it (JSON: tuples are lists)
    stored = json.loads(json.dumps(asdict(TrialConfig(prompt="line", source="oracle", llm="openai",
                                                      action_model="m.pt"))))
    assert TrialConfig(prompt="line", source="oracle").differences(stored) == []
    assert TrialConfig(prompt="line", source="pipeline").differences({**stored, "source": "pipeline"}) == \
        ["action_model", "llm"]
