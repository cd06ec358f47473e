"""The soft segment planner (Algorithm 1) with the rule-based reasoner, and the grid rules."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import pytest

from pipeline.llm import make_backend
from scripted_backend import ScriptedBackend
from pipeline.planner import PlannerConfig, gravity_valid, occupancy_iou, plan, plan_additions, plan_removals

PAPER_SHAPES = ["X", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery"]
LINE_VARIANTS = ["a long line", "a short line", "a thick line", "a thin line", "a curved line", "a tall line"]


@pytest.fixture(scope="module")
def rule():
    return make_backend("rule")


@pytest.mark.parametrize("shape", PAPER_SHAPES)
def test_paper_shape_plan_is_valid_and_matches_the_prior(rule, shape):
    p = plan(shape, rule)
    assert gravity_valid(p["cells"])
    assert all(0 <= v <= 4 for c in p["cells"] for v in c)
    assert len(p["cells"]) >= 3
    assert occupancy_iou(p["cells"], p["prior"]["cells"]) >= 0.8
    assert p["stopped"] == "termination"
    assert p["llm"]["is_llm"] is False
    assert set(p) >= {"prompt", "cells", "iterations", "prior", "config"}
    json.dumps(p)


def test_line_variants_give_six_different_plans(rule):
    occ = {s: frozenset(map(tuple, plan(s, rule)["cells"])) for s in LINE_VARIANTS + ["line"]}
    assert len({occ[s] for s in LINE_VARIANTS}) == 6
    # a thin line is the line's balls, thinner in its smooth goal (tests/pipeline/prior/test_prior_templates.py)
    assert occ["a thin line"] == occ["line"]
    assert len(occ["a long line"]) > len(occ["line"]) > len(occ["a short line"])
    assert max(c[2] for c in occ["a tall line"]) == 1
    assert max(c[1] for c in occ["a thick line"]) - min(c[1] for c in occ["a thick line"]) == 1


def test_flat_shapes_plan_from_a_blank_grid_3d_shapes_from_the_prior(rule):
    flat = plan("X", rule)
    assert flat["prior"]["used"] is False and flat["iterations"][0]["gamma"] is True
    assert any(r["role"] == "planner" and r["applied"] for r in flat["iterations"])
    tall = plan("pyramid", rule)
    assert tall["prior"]["used"] is True and tall["iterations"][1]["role"] == "prior"


def test_layer_by_layer_adds_alternate_with_removals():
    rule = make_backend("rule", layers_per_call=1)
    # a column planned from a blank grid: force gamma(p) = True with a scripted assistance answer
    class Assist(type(rule)):
        def _assistance(self, shape, payload):
            return {"need_help": False, "reason": "test"}
    p = plan("column", Assist(layers_per_call=1))
    roles = [r["role"] for r in p["iterations"] if r["role"] in ("planner", "removal")]
    assert roles[:4] == ["planner", "removal", "planner", "removal"]
    adds = [r for r in p["iterations"] if r["role"] == "planner" and r["applied"]]
    assert len(adds) == 4 and all(len({c[2] for c in r["applied"]}) == 1 for r in adds)
    assert occupancy_iou(p["cells"], p["prior"]["cells"]) == 1.0


def test_iteration_cap_ends_a_runaway_loop():
    backend = ScriptedBackend(lambda req, msgs: {
        "assistance": '{"need_help": false}', "termination": '{"done": false}',
        "planner": '{"add": [[0, 0, 0]]}', "removal": '{"remove": [[0, 0, 0]]}'}[req.role])
    p = plan("line", backend, PlannerConfig(max_iterations=7))
    assert p["stopped"] == "iteration cap"
    assert sum(r["role"] in ("planner", "removal") for r in p["iterations"]) == 7
    assert p["cells"] == [[0, 0, 0]]  # added on even iterations, removed on odd ones; 7 ends on an add


def test_plan_additions_orders_and_drops_with_reasons():
    added, dropped = plan_additions([(1, 1, 1), (1, 1, 0), (2, 2, 2), (1, 1, 0), (0, 0, 0)], [(0, 0, 0)])
    assert added == [(1, 1, 0), (1, 1, 1)]
    reasons = {tuple(d["cell"]): d["reason"] for d in dropped}
    assert "already placed" in reasons[(0, 0, 0)]
    assert "unsupported" in reasons[(2, 2, 2)]
    assert any(d["reason"] == "listed twice" for d in dropped)


def test_plan_removals_refuses_to_leave_cells_floating():
    order = [(0, 0, 0), (0, 0, 1), (0, 0, 2), (3, 3, 0)]
    removed, dropped = plan_removals([(0, 0, 0), (3, 3, 0), (4, 4, 4)], order)
    assert removed == [(3, 3, 0)]
    assert any("supports [0, 0, 1]" in d["reason"] for d in dropped)
    assert any(d["reason"] == "not placed" for d in dropped)
    removed, _ = plan_removals([(0, 0, 0), (0, 0, 1), (0, 0, 2)], order)
    assert removed == [(0, 0, 2), (0, 0, 1), (0, 0, 0)]


def test_gravity_valid():
    assert gravity_valid([[0, 0, 0], [0, 0, 1]])
    assert not gravity_valid([[0, 0, 1], [0, 0, 0]])
    assert not gravity_valid([[0, 0, 0], [0, 0, 0]])
    assert not gravity_valid([[0, 0, 5]])


def test_cli_prints_pure_json_and_writes_plan_and_log(tmp_path):
    from pipeline.cli.main import main

    out, log = tmp_path / "plan.json", tmp_path / "events.jsonl"
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["plan", "--prompt", "a tall line", "--out", str(out), "--log", str(log)])
    assert rc == 0
    printed = json.loads(buf.getvalue())
    assert printed["cells"] == json.loads(out.read_text())["cells"]
    assert printed["config"]["llm"] == "rule"
    kinds = [json.loads(line)["kind"] for line in log.read_text().splitlines()]
    assert "llm" in kinds and "planner" in kinds


def test_cli_bad_input_exits_2(capsys):
    from pipeline.cli.main import main

    assert main(["plan", "--prompt", "line", "--llm", "nope"]) == 2
    assert "Available" in capsys.readouterr().err
    assert main(["plan", "--prompt", "line", "--prior", "nope"]) == 2
    assert main(["plan", "--prompt", "  "]) == 2


def test_a_recorded_plan_replays_exactly_without_the_reasoner(tmp_path):
    recorded = plan("airplane", make_backend("rule", cache_dir=str(tmp_path)))
    replayed = plan("airplane", make_backend("replay", cache_dir=str(tmp_path)))
    assert replayed["cells"] == recorded["cells"]
    assert replayed["iterations"] == recorded["iterations"]
    assert len(list(tmp_path.glob("*.json"))) == sum(r["role"] not in ("prior",) for r in recorded["iterations"])


def test_a_prior_with_floating_cells_gives_a_valid_plan_and_stops(monkeypatch):
    import numpy as np

    import pipeline.prior as prior_mod
    from pipeline.prior.base import PriorResult

    occ = np.zeros((5, 5, 5), dtype=bool)
    occ[2, 2, 0:3] = True  # a column ...
    occ[0, 0, 2] = occ[4, 4, 3] = True  # ... and two floating cells (as a noisy Point-E cloud gives)
    fake = PriorResult(cloud=np.zeros((1, 3), np.float32), occupancy=occ, name="noisy", backend="test")
    monkeypatch.setattr(prior_mod, "shape_prior", lambda prompt, name="templates", seed=0: fake)
    p = plan("column", make_backend("rule"))
    assert p["cells"] == [[2, 2, 0], [2, 2, 1], [2, 2, 2]]
    init = next(r for r in p["iterations"] if r["role"] == "prior")
    assert sorted(d["cell"] for d in init["dropped"]) == [[0, 0, 2], [4, 4, 3]]
    assert all("unsupported" in d["reason"] for d in init["dropped"])
    assert p["stopped"] == "termination"
