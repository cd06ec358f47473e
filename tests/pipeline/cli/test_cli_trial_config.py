"""One precedence for the trial commands (defaults < --config FILE < flags < --set), each default written
once in TrialConfig, and a batch's trials made from one TrialConfig template."""

from __future__ import annotations

import json

import pytest

from pipeline.cli.main import build_parser
from pipeline.cli.run_cmd import _config_from_args, default_action_model, default_press_model, trial_config_from_args
from pipeline.common.errors import InputError
from pipeline.runner.batch import BatchConfig, TrialSpec
from pipeline.runner.config import TrialConfig


def _cfg(*argv: str) -> TrialConfig:
    return _config_from_args(build_parser().parse_args(list(argv)))


def test_no_flags_give_trialconfigs_defaults():
    cfg = _cfg("run", "--prompt", "X", "--out", "o")
    assert cfg == TrialConfig(prompt="X", source="pipeline", action_model=default_action_model(),
                              press_model=default_press_model())
    oracle = _cfg("oracle", "--prompt", "X", "--out", "o")
    assert oracle == TrialConfig(prompt="X", source="oracle") and oracle.action_model is None


def test_flags_set_their_fields():
    cfg = _cfg("run", "--prompt", "X", "--out", "o", "--preset", "default", "--seed", "3", "--world",
               "placement_error=0.001", "--prior", "templates", "--nearest", "--max-refine-steps", "0",
               "--llm", "replay", "--llm-option", "cache_dir=c", "--fallback", "rule", "--grasps", "rule")
    assert (cfg.preset, cfg.seed, cfg.world, cfg.nearest, cfg.max_refine_steps) == ("default", 3,
                                                                                     {"placement_error": 0.001}, True, 0)
    assert (cfg.llm, cfg.llm_options, cfg.llm_fallback, cfg.grasps, cfg.action_model) == (
        "replay", {"cache_dir": "c"}, "rule", "rule", None)  # no refinement: no default checkpoint
    o = _cfg("oracle", "--prompt", "X", "--out", "o", "--candidates", "3", "--presses", "2")
    assert (o.oracle_candidates, o.oracle_presses) == (3, 2)


def test_config_file_then_flags_then_set(tmp_path):
    f = tmp_path / "c.json"
    f.write_text(json.dumps({"prompt": "line", "max_refine_steps": 3, "oracle_min_gain": 0.01,
                             "world": {"placement_error": 0.002}}))
    base = ("oracle", "--out", "o", "--config", str(f))
    assert _cfg(*base).max_refine_steps == 3 and _cfg(*base).prompt == "line"
    assert _cfg(*base, "--max-refine-steps", "5").max_refine_steps == 5
    assert _cfg(*base, "--max-refine-steps", "5", "--set", "max_refine_steps=7").max_refine_steps == 7
    assert _cfg(*base, "--world", "material.yield_stress=2000").world == {"placement_error": 0.002,
                                                                         "material.yield_stress": 2000}
    assert _cfg(*base, "--set", "oracle_min_gain=0.005").oracle_min_gain == 0.005
    with pytest.raises(InputError, match="nope"):
        _cfg(*base, "--set", "nope=1")


def test_a_trial_json_is_read_from_its_config_and_cannot_change_the_command(tmp_path):
    f = tmp_path / "trial.json"
    f.write_text(json.dumps({"status": "done", "config": {"prompt": "X", "source": "oracle", "seed": 4}}))
    assert _cfg("oracle", "--out", "o", "--config", str(f), "--seed", "5").seed == 5
    with pytest.raises(InputError, match="source"):
        _cfg("run", "--out", "o", "--config", str(f))
    with pytest.raises(InputError, match="unknown key"):
        f.write_text(json.dumps({"prompt": "X", "steps": 3}))
        _cfg("run", "--out", "o", "--config", str(f))


def test_a_batch_is_made_from_one_template():
    args = build_parser().parse_args(["trials", "--prompt", "X", "--sources", "pipeline,oracle", "--out", "b",
                                      "--preset", "default", "--llm", "replay", "--candidates", "3",
                                      "--max-refine-steps", "2"])
    batch = BatchConfig(trials=[TrialSpec("X", 1, "pipeline"), TrialSpec("X", 1, "oracle")],
                        trial=trial_config_from_args(args))
    pipe, oracle = (batch.trial_config(s) for s in batch.trials)
    assert (pipe.prompt, pipe.seed, pipe.preset, pipe.llm, pipe.max_refine_steps) == ("X", 1, "default", "replay", 2)
    assert pipe.oracle_candidates == TrialConfig.oracle_candidates  # the other source's fields stay default
    assert (oracle.source, oracle.oracle_candidates, oracle.llm, oracle.action_model) == ("oracle", 3, "rule", None)
    again = BatchConfig(**json.loads(json.dumps({**batch.to_dict(), "trials": [vars(s) for s in batch.trials]})))
    assert again.trial == batch.trial  # trials.json's config reads back
