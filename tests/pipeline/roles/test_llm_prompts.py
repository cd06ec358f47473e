"""The prompt files: one per role, each stating the grid, the constraints and the reply format."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.prompts import PROMPT_DIR, load_prompt, render
from pipeline.roles import schemas
from pipeline.roles.requests import REQUEST_BUILDERS

ROLES = ["assistance", "planner", "removal", "termination", "subgoal", "rating"]


def _build(role: str):
    clusters = np.random.default_rng(0).uniform(-0.03, 0.03, size=(10, 50, 3))
    clusters[..., 2] = np.abs(clusters[..., 2])
    args = {"assistance": ("airplane",), "planner": ("airplane", [[2, 2, 0]], 2, [[2, 2, 0], [2, 3, 0]]),
            "removal": ("airplane", [[2, 2, 0]], 3), "termination": ("airplane", [[2, 2, 0]], 4, []),
            "subgoal": ("airplane", clusters), "rating": ("airplane", clusters)}[role]
    return REQUEST_BUILDERS[role](*args)


@pytest.mark.parametrize("role", ROLES)
def test_prompt_file_and_request(role):
    assert (PROMPT_DIR / f"{role}.txt").is_file()
    req = _build(role)
    assert req.role == role and req.schema is schemas.SCHEMAS[role]
    assert "$" not in req.prompt  # every placeholder filled
    assert '"airplane"' in req.prompt and "REPLY with only one JSON object" in req.prompt
    for key in req.schema["required"]:
        assert f'"{key}"' in req.prompt
    assert req.payload["shape_prompt"] == "airplane"


@pytest.mark.parametrize("role", ["assistance", "planner", "removal", "termination"])
def test_grid_roles_state_grid_gravity_and_reachability(role):
    text = _build(role).prompt
    for phrase in ("5 x 5 x 5", "1.5 cm", "Gravity", "Reachability", "(i-2)*1.5 cm", "k = 0 rests on the table"):
        assert phrase in text


@pytest.mark.parametrize("role", ["subgoal", "rating"])
def test_cluster_roles_state_the_ordering(role):
    text = _build(role).prompt
    assert "CLUSTER ORDERING" in text and "cluster 0" in text and "ties by x then y" in text


def test_planner_prompt_shows_the_prior_only_when_given():
    assert "text-to-3D model suggested" in _build("planner").prompt
    assert "text-to-3D model suggested" not in REQUEST_BUILDERS["planner"]("line", [], 0).prompt


def test_unknown_prompt_lists_the_valid_ones():
    with pytest.raises(KeyError, match="Available: .*planner"):
        load_prompt("poetry")
    with pytest.raises(KeyError):
        render("planner", shape="x")  # missing placeholders fail loudly
