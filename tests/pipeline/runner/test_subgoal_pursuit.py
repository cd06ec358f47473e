"""The sub-goal contract in the pipeline (DESIGN.md "Sub-goals"): a sub-goal over several clusters is acted on
as one region, pursued for up to K actions with the clay perceived after each, recorded in every step's
action.json, resumed inside a pursuit to the same actions, and bad modifications are refused with their
reason while the trial goes on."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from pipeline.cli.main import main
from pipeline.common.io import read_jsonl
from pipeline.runner import TrialConfig
from pipeline.runner import pipeline_sculptor
from pipeline.runner.trial import config_of_trial, run_trial
from pipeline.trial import TrialReader
from trial_digest import Killed
from trial_digest import trial_digest as _digest

RULE_BACKEND = pipeline_sculptor.make_backend_for  # the trial's own reasoner (the pursued fixture scripts it)
WHOLE_FLATTEN = json.dumps({"done": False, "reason": "scripted: flatten the whole shape",
                            "modifications": [{"cluster": list(range(10)), "function": "flatten",
                                               "direction": [0, 0, -1], "weight": 1.0}]})


def _cfg(**kw) -> TrialConfig:
    base = TrialConfig(prompt="line", seed=0, preset="ci", source="pipeline", grasps="rule", press_source="rule",
                       effect_model=False, max_refine_steps=3, render_cameras=("iso",))
    return replace(base, **kw)


@pytest.fixture(scope="module")
def pursued(tmp_path_factory):
    """A line trial whose one sub-goal is the whole shape flattened, pursued for K = 3 presses."""
    mp = pytest.MonkeyPatch()
    from pipeline.reasoner.rule import RuleReasoner
    from pipeline.runner import pipeline_sculptor

    asked = []

    class Scripted(RuleReasoner):
        def _complete(self, messages, req):
            if req.role != "subgoal":
                return super()._complete(messages, req)
            asked.append(req)
            return WHOLE_FLATTEN

    mp.setattr(pipeline_sculptor, "make_backend_for",
               lambda cfg, writer: Scripted(prior=cfg.prior, seed=cfg.seed, cache_dir=str(writer.root / "llm_cache")))
    out = tmp_path_factory.mktemp("pursuit") / "whole"
    meta = run_trial(_cfg(), out)
    yield out, meta, asked, mp
    mp.undo()


def test_a_subgoal_over_the_whole_shape_is_pursued_for_k_presses(pursued):
    out, meta, asked, _ = pursued
    assert meta["status"] == "done", meta.get("reason")
    steps = [s for s in TrialReader(out).steps() if s.action.get("phase") == "refinement"]
    assert [s.action["kind"] for s in steps] == ["press"] * 3
    assert len(asked) == 1  # one ask: the next two presses pursue the same sub-goal
    for n, s in enumerate(steps, start=1):
        a = s.action
        assert a["subgoal_pursuit"] == {"action": n, "of": 3, "asked_at": 0}
        assert isinstance(a["modification"]["cluster"], list) and len(a["modification"]["cluster"]) == 10
        assert a["modification"]["volume"] == "kept" and a["modification"]["function"] == "flatten"
        assert a["chosen_by"].startswith("press rule on cluster")
        assert a["subgoal"]["modifications"][0]["cluster"] == list(range(10))
    # each press brought the region closer to the one sub-goal, as the refine events measured it
    refine = [e for e in read_jsonl(out / "events.jsonl") if e["kind"] == "refine"]
    assert all(e["cd_to_subgoal_after"] < e["cd_to_subgoal_before"] for e in refine)
    assert refine[1]["cd_to_subgoal_before"] == pytest.approx(refine[0]["cd_to_subgoal_after"])
    # the pursued region is pressed where it stands highest: three different places
    xy = {(round(s.action["press"]["x"], 3), round(s.action["press"]["y"], 3)) for s in steps}
    assert len(xy) == 3


def test_a_trial_killed_inside_a_pursuit_resumes_to_the_same_actions(pursued, tmp_path):
    out, _, asked, _ = pursued
    n_asked = len(asked)

    def kill_after_first_press(i, info):
        if info["kind"] == "press":
            raise Killed()

    with pytest.raises(Killed):
        run_trial(_cfg(), tmp_path / "cut", on_step=kill_after_first_press)
    resumed = run_trial(config_of_trial(tmp_path / "cut"), tmp_path / "cut", resume=True)
    assert resumed["status"] == "done"
    a, b = _digest(out), _digest(tmp_path / "cut")
    assert sorted(a) == sorted(b)
    assert [k for k in a if a[k] != b[k]] == []
    assert len(asked) == n_asked + 1  # the resumed trial went on pursuing: no new ask after the first


def test_k_one_asks_after_every_action(pursued, tmp_path):
    _, _, asked, _ = pursued
    n_asked = len(asked)
    meta = run_trial(_cfg(subgoal_actions=1, max_refine_steps=2), tmp_path / "k1")
    assert meta["status"] == "done"
    steps = [s for s in TrialReader(tmp_path / "k1").steps() if s.action.get("phase") == "refinement"]
    assert [s.action["subgoal_pursuit"]["action"] for s in steps] == [1, 1]
    assert len(asked) == n_asked + 2


def test_refused_modifications_are_logged_and_the_trial_goes_on(script_subgoals, tmp_path):
    bad = json.dumps({"done": False, "reason": "scripted: bad clusters", "modifications": [
        {"cluster": [], "function": "flatten", "direction": [0, 0, -1], "weight": 0.5},
        {"cluster": [3, 12], "function": "thin", "direction": [1, 0, 0], "weight": 0.5}]})
    made = script_subgoals(bad)
    meta = run_trial(_cfg(max_refine_steps=2), tmp_path / "bad")
    assert meta["status"] == "done", meta.get("reason")
    assert len(made[-1].requests) == 3  # asked again while every modification was refused, then done
    ev = read_jsonl(tmp_path / "bad" / "events.jsonl")
    refused = [e for e in ev if e["kind"] == "modification_refused"]
    assert any("empty" in e["reason"] for e in refused) and any("outside" in e["reason"] for e in refused)
    done = [e for e in ev if e["kind"] == "refine"]
    assert [e["outcome"] for e in done] == ["done"]
    # the refused ones are told to the reasoner on the next ask
    assert made[-1].requests[1].payload["unavailable"]


@pytest.mark.parametrize("override, field", [("subgoal_actions=0", "subgoal_actions"),
                                             ("subgoal_volume=lots", "subgoal_volume"),
                                             ("own_presses=-1", "own_presses"), ("oracle_beam=-1", "oracle_beam"),
                                             ("oracle_surface_weight=11", "oracle_surface_weight")])
def test_bad_subgoal_settings_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, override, field):
    out = tmp_path / "t"
    rc = main(["run", "--prompt", "line", "--preset", "ci", "--out", str(out), "--set", override])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and field in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_a_squeeze_judged_with_its_press_is_followed_by_that_press(tmp_path, monkeypatch):
    """With the effect model, a volume-kept lengthening's squeeze is judged together with the press that
    completes it; the pair the model predicts best is made over two steps of one pursuit, the press as
    planned (the first step records it as "then")."""
    monkeypatch.setattr(pipeline_sculptor, "make_backend_for", RULE_BACKEND)  # the rule reasoner's own sub-goals
    meta = run_trial(_cfg(effect_model=True, max_refine_steps=2), tmp_path / "pair")
    assert meta["status"] == "done", meta.get("reason")
    first, second = [s.action for s in TrialReader(tmp_path / "pair").steps()[4:]]
    assert first["kind"] == "grasp" and "then pressed down along it" in first["chosen_by"]
    assert second["kind"] == "press" and {k: pytest.approx(v) for k, v in first["then"].items()} == second["press"]
    assert second["subgoal_pursuit"] == {"action": 2, "of": 3, "asked_at": 0} and "planned" in second
    judged = [p for p in first["effect_model"] if "then pressed" in p["chosen_by"]]
    assert judged and min(p["after_mm"] for p in first["effect_model"]) == min(p["after_mm"] for p in judged)


def test_the_papers_forms_are_one_action_each(script_subgoals, tmp_path):
    """A sub-goal in the paper's one-axis form is made by one action, as in the paper (the join pass squeezes
    each ball once); the reasoner is asked again after it."""
    flat = json.dumps({"done": False, "reason": "scripted", "modifications": [
        {"cluster": 0, "function": "flatten", "direction": [0, 0, -1], "weight": 1.0, "volume": "paper"}]})
    made = script_subgoals(flat)
    meta = run_trial(_cfg(max_refine_steps=2), tmp_path / "paper")
    assert meta["status"] == "done", meta.get("reason")
    steps = [s for s in TrialReader(tmp_path / "paper").steps() if s.action.get("phase") == "refinement"]
    assert [s.action["subgoal_pursuit"]["action"] for s in steps] == [1, 1]
    assert [s.action["modification"]["volume"] for s in steps] == ["paper", "paper"]
    assert len(made[-1].requests) == 2


def test_own_presses_act_where_the_reasoner_says_done_and_only_when_asked(script_subgoals, tmp_path):
    """With ``own_presses`` the pipeline tries a flatten of the clusters standing highest where the reasoner says
    done, and makes the first the effect model predicts closer; off (the default) the reasoner's done ends it."""
    done = json.dumps({"done": True, "modifications": [], "reason": "scripted: done"})
    script_subgoals(done)
    off = run_trial(_cfg(effect_model=True, max_refine_steps=1), tmp_path / "off")
    assert off["status"] == "done"
    assert [s.action.get("phase") for s in TrialReader(tmp_path / "off").steps()].count("refinement") == 0
    script_subgoals(done)
    on = run_trial(_cfg(effect_model=True, max_refine_steps=1, own_presses=2), tmp_path / "on")
    assert on["status"] == "done"
    (step,) = [s.action for s in TrialReader(tmp_path / "on").steps() if s.action.get("phase") == "refinement"]
    assert step["kind"] == "press" and step["subgoal"]["own"].startswith("the pipeline's own press (scripted: done)")
    assert step["modification"]["function"] == "flatten" and step["modification"]["volume"] == "kept"
    assert isinstance(step["effect_model"], list)  # judged by the effect model
