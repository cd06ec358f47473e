"""Algorithm 1's removal role in the offline reasoner: a prior that over-fills (stray cells around the
shape, as a noisy Point-E cloud leaves) is placed as proposed, and the removal role takes the strays out."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.planner import PlannerConfig, plan
from pipeline.planner.grid import gravity_valid
from pipeline.prior import PRIORS, PriorResult, shape_prior
from pipeline.prior.shapes import TEMPLATES
from pipeline.reasoner.rule import RuleReasoner

STRAYS = [(1, 4, 0), (4, 4, 0), (4, 4, 1)]  # apart from the thick line's rows y = 1, 2 (no shared face, edge or corner)


def _noisy(prompt: str, seed: int = 0) -> PriorResult:
    clean = shape_prior(prompt)
    occ = clean.occupancy.copy()
    for c in STRAYS:
        occ[c] = True
    return PriorResult(cloud=clean.cloud, occupancy=occ, name=f"noisy {clean.name}", backend="noisy_test")


@pytest.fixture
def noisy_prior(monkeypatch):
    monkeypatch.setitem(PRIORS._items, "noisy_test", lambda **kw: _noisy)
    yield "noisy_test"


def test_removal_takes_the_strays_out_of_an_over_full_prior(noisy_prior):
    p = plan("a thick line", RuleReasoner(prior=noisy_prior), PlannerConfig(prior=noisy_prior))
    line = {tuple(c) for c in shape_prior("a thick line").cells()}
    assert {tuple(c) for c in p["cells"]} == line and gravity_valid(p["cells"])
    removals = [r for r in p["iterations"] if r["role"] == "removal" and r["applied"]]
    assert len(removals) == 1
    assert sorted(map(tuple, removals[0]["applied"])) == sorted(STRAYS)
    assert removals[0]["applied"].index([4, 4, 1]) < removals[0]["applied"].index([4, 4, 0])  # top-down
    assert p["stopped"] == "termination"


def test_body_cells_drop_small_parts_only():
    noisy = _noisy("a thick line")
    assert {tuple(c) for c in noisy.body_cells()} == {tuple(c) for c in shape_prior("a thick line").cells()}
    occ = np.zeros((5, 5, 5), dtype=bool)
    occ[0, 0, 0] = occ[4, 4, 0] = True  # two parts of one cell: neither is small beside the other
    r = PriorResult(cloud=np.zeros((1, 3), np.float32), occupancy=occ, name="two")
    assert len(r.body_cells()) == 2


@pytest.mark.parametrize("name", sorted(TEMPLATES))
def test_no_template_has_strays(name):
    r = shape_prior(name.replace("_", " ")) if name not in ("x",) else shape_prior("X")
    assert r.name == name and r.body_cells() == r.cells()
