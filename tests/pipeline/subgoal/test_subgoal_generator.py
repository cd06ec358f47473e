"""Sub-goals: prompt + 10 ordered clusters -> modifications applied to the 256-point clusters;
the rule-based reasoner's geometric answers, and the rating request the evaluation uses."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.geometry.distances import chamfer
from pipeline.geometry.sampling import resample_to
from pipeline.llm import make_backend
from scripted_backend import ScriptedBackend
from pipeline.perception import cluster_order, kmeans
from pipeline.perception.synthetic import balls_particles
from pipeline.prior import shape_prior
from pipeline.prior.align import align_template
from pipeline.roles.requests import rating_request, subgoal_request
from pipeline.subgoal import SubgoalConfig, generate_subgoal


def clusters_of(cells, seed: int = 0) -> np.ndarray:
    """Clay made of balls at ``cells``, clustered into 10 ordered clusters of 256 points: (10, 256, 3)."""
    rng = np.random.default_rng(seed)
    pts = balls_particles(cells, 200, rng)
    centres, labels = kmeans(pts, 10, rng)
    return np.stack([resample_to(pts[labels == o], 256, rng) for o in cluster_order(centres)]).astype(np.float64)


@pytest.fixture(scope="module")
def rule():
    return make_backend("rule")


def _cd_to_template(shape: str, clusters: np.ndarray) -> float:
    aligned, _ = align_template(shape_prior(shape).cloud, clusters.reshape(-1, 3))
    return chamfer(clusters.reshape(-1, 3), aligned)


def test_rule_subgoal_makes_a_squat_column_taller(rule):
    """A column of two layers is too low: the reasoner asks for a change that makes clay taller (a squeeze
    raises what it narrows), and what it expects of it is closer to the column."""
    from pipeline.subgoal.search import expected_stack

    squat = clusters_of([c for c in shape_prior("column").cells() if c[2] < 2])
    res = generate_subgoal("column", squat, rule)
    assert res.ok and not res.done and res.modifications
    assert res.goal_clusters.shape == (10, 256, 3) and res.goal_clusters.dtype == np.float32
    expected = squat.copy()
    for m in res.modifications:
        expected = expected_stack(expected, m)
    assert expected[..., 2].max() > squat[..., 2].max()
    assert _cd_to_template("column", expected) < _cd_to_template("column", squat)


def test_rule_search_thins_a_diagonal_bar_across_its_diagonal():
    from pipeline.subgoal.search import greedy_modifications

    rng = np.random.default_rng(0)
    t = rng.uniform(-0.03, 0.03, 4000)
    across = rng.uniform(-1, 1, 4000)
    z = rng.uniform(0.0, 0.015, 4000)
    bar = lambda w: np.stack([t + across * w / np.sqrt(2), t - across * w / np.sqrt(2), z], 1)  # noqa: E731
    clay = bar(0.0075)[:2560].reshape(10, 256, 3)
    template = bar(0.004)
    template[:, 2] *= 0.0075 / 0.004  # the same clay, thinner: taller by as much (a squeeze keeps the volume)
    res = greedy_modifications(clay, template, max_modifications=1, groups=False, volume="paper")
    mod = res.modifications[0]
    assert not res.done and mod.function in ("thin", "shorten")
    d = np.asarray(mod.direction)
    # narrowed along the (1, -1) diagonal: thin across (1, 1), or (the same change) shorten along (1, -1)
    narrowed = np.array([d[1], -d[0]]) if mod.function == "thin" else d[:2]
    assert abs(abs(narrowed[0]) - abs(narrowed[1])) < 1e-9 and narrowed[0] * narrowed[1] < 0
    assert res.distances[-1] < res.distances[0]


def test_rule_subgoal_is_done_when_the_clay_matches(rule):
    """Clay that is already the smooth goal's visible surface needs no modification."""
    from pipeline.prior.goal import goal_for

    surface = np.asarray(goal_for("line", shape_prior("line").cells()).surface, np.float64)
    rng = np.random.default_rng(0)
    centres, labels = kmeans(surface, 10, rng)
    clusters = np.stack([resample_to(surface[labels == o], 256, rng) for o in cluster_order(centres)])
    res = generate_subgoal("line", clusters, rule)
    assert res.ok and res.done and res.modifications == []


def test_rule_subgoal_flattens_placed_balls_toward_the_smooth_goal(rule):
    """Balls at the prior's cells stand a ball high; the smooth line of their volume is lower: the first
    sub-goal lowers the clay (a flatten, or with the volume kept a lengthening along the line, which makes
    it lower and narrower too)."""
    from pipeline.subgoal.search import expected_stack

    balls = clusters_of(shape_prior("line").cells())
    res = generate_subgoal("line", balls, rule)
    assert res.ok and not res.done
    after = expected_stack(balls, res.modifications[0])
    assert np.quantile(after[..., 2], 0.9) < np.quantile(balls[..., 2], 0.9) - 5e-4
    paper = generate_subgoal("line", balls, rule, SubgoalConfig(volume="paper"))  # the paper's forms: a press
    assert paper.modifications[0].function == "flatten" and paper.modifications[0].volume == "paper"


def test_rule_subgoal_lengthens_the_placed_xs_balls_along_their_bars_before_anything_else(rule):
    """The X's balls rest 6 mm apart on its diagonals: the reasoner's first sub-goals lengthen them along
    the diagonals (pipeline.subgoal.join.bar_lengthenings), whatever the perceived pieces. The clay as the
    cameras see it: the balls' surfaces."""
    from pipeline.perception.synthetic import surface_particles

    rng = np.random.default_rng(0)
    pts = balls_particles(shape_prior("X").cells(), 800, rng)
    pts = pts[surface_particles(pts)]
    centres, labels = kmeans(pts, 10, rng)
    clusters = np.stack([resample_to(pts[labels == o], 256, rng) for o in cluster_order(centres)]).astype(np.float64)
    res = generate_subgoal("X", clusters, rule)
    assert res.ok and not res.done and len(res.modifications) == 3
    assert "still as placed" in res.reply["answer_reason"]
    for m in res.modifications:
        assert m.function == "lengthen" and abs(abs(m.direction[0]) - abs(m.direction[1])) < 0.12  # within 5 degrees


def test_rule_subgoal_does_not_propose_what_is_unavailable(rule):
    clusters = clusters_of(shape_prior("line").cells())
    first = generate_subgoal("line", clusters, rule).modifications[0]
    again = generate_subgoal("line", clusters, rule, unavailable=[first.to_dict()])
    assert again.ok and first.to_dict() not in [m.to_dict() for m in again.modifications]


def test_several_modifications_applied_in_order_and_invalid_ones_dropped():
    clusters = clusters_of(shape_prior("chair").cells())
    reply = {"done": False, "reason": "r", "modifications": [
        {"cluster": 9, "function": "lengthen", "direction": [0, 0, 1], "weight": 1.0},
        {"cluster": 0, "function": "thin", "direction": [0, 0, 1], "weight": 0.5},  # no x-y part
        {"cluster": 3, "function": "flatten", "direction": [0, 0, -1], "weight": 1.0},
        {"cluster": 4, "function": "shorten", "direction": [1, 0, 0], "weight": 0.5},
    ]}
    backend = ScriptedBackend([json.dumps(reply)], max_retries=0)
    res = generate_subgoal("chair", clusters, backend, SubgoalConfig(max_modifications=2))
    assert [(m.cluster, m.function) for m in res.modifications] == [(9, "lengthen"), (3, "flatten")]
    reasons = [d["reason"] for d in res.dropped]
    assert len(reasons) == 2 and "direction" in reasons[0] and "more than 2" in reasons[1]
    top = clusters[9]
    assert np.ptp(res.goal_clusters[9][:, 2]) == pytest.approx(2 * np.ptp(top[:, 2]), rel=1e-4)
    assert np.allclose(res.goal_clusters[[1, 2, 5, 6, 7, 8]], clusters[[1, 2, 5, 6, 7, 8]], atol=1e-6)


def test_done_answer_ends_refinement_and_ignores_modifications():
    clusters = clusters_of(shape_prior("X").cells())
    reply = '{"done": true, "modifications": [{"cluster": 1, "function": "thin", "direction": [1, 0, 0], "weight": 1}]}'
    res = generate_subgoal("X", clusters, ScriptedBackend([reply]))
    assert res.done and res.modifications == [] and np.allclose(res.goal_clusters, clusters, atol=1e-6)
    assert "done" in res.dropped[0]["reason"]


def test_failed_reply_leaves_the_goal_unchanged():
    clusters = clusters_of(shape_prior("X").cells())
    res = generate_subgoal("X", clusters, ScriptedBackend(["nonsense"], max_retries=1))
    assert not res.ok and not res.done and res.reply["attempts"] == 2
    assert np.allclose(res.goal_clusters, clusters, atol=1e-6)


def test_subgoal_prompt_lists_the_fifty_point_view_and_the_constraints():
    clusters = clusters_of(shape_prior("pyramid").cells())
    req = subgoal_request("pyramid", clusters[:, :50])
    assert req.prompt.count("point at") == 500
    assert "cluster 0 is always at the bottom" in req.prompt
    for fn in ("lengthen", "shorten", "flatten", "thin"):
        assert fn in req.prompt
    assert np.asarray(req.payload["clusters"]).shape == (10, 50, 3)


def test_rating_request_and_rule_rating(rule):
    x = clusters_of(shape_prior("X").cells())[:, :50]
    req = rating_request("X", x)
    assert req.role == "rating" and req.schema["required"] == ["rating", "reason"]
    assert "1 to 5" in req.prompt and req.prompt.count("point at") == 500
    good = rule.ask(req).value["rating"]
    bad = rule.ask(rating_request("column", x)).value["rating"]
    assert 1 <= bad < good <= 5
    with pytest.raises(ValueError):
        rating_request("X", np.zeros((10, 50)))


@pytest.mark.parametrize("mod", [
    {"cluster": 0, "function": "flatten", "direction": [0, 0, -1], "weight": 0.5},
    {"cluster": 0, "function": "thin", "direction": [1, 0, 0], "weight": 1.0},
    {"cluster": 0, "function": "shorten", "direction": [0, 1, 0], "weight": 0.5},
    {"cluster": 0, "function": "shorten", "direction": [0, 0, 1], "weight": 0.5},
    {"cluster": 0, "function": "lengthen", "direction": [1, 0, 0], "weight": 0.5},
    {"cluster": 0, "function": "lengthen", "direction": [0, 0, 1], "weight": 1.0},
], ids=lambda m: f"{m['function']}-{m['direction']}")
def test_expected_effect_keeps_the_clays_volume(mod):
    """What the reasoner expects of a modification keeps the box the clay fills: product of the extents
    (heights above the floor), within sampling."""
    from pipeline.geometry.modify import Modification
    from pipeline.subgoal.search import expected_effect

    rng = np.random.default_rng(0)
    box = rng.uniform([-0.01, -0.006, 0.0], [0.01, 0.006, 0.012], size=(4000, 3))
    after = expected_effect(box, Modification.from_dict(mod))
    vol = lambda p: float(np.prod(np.ptp(p, axis=0)))  # noqa: E731
    assert vol(after) == pytest.approx(vol(box), rel=0.02)
    assert after[:, 2].min() == pytest.approx(box[:, 2].min())  # it rests where it rested


def test_rule_search_step_margin_judges_the_answer_as_a_whole():
    """With ``step_margin`` the answer's modifications together must gain ``margin``: a margin between the
    best single step's gain and the three steps' together is refused step by step and accepted as a whole;
    a margin above what the three steps gain together is refused either way."""
    from pipeline.subgoal.search import greedy_modifications

    squat = clusters_of([c for c in shape_prior("column").cells() if c[2] < 2])
    template, _ = align_template(shape_prior("column").cloud, squat.reshape(-1, 3))
    free = greedy_modifications(squat, template, max_modifications=3, margin=0.0, min_gain_m=0.0)
    d = free.distances
    assert len(d) == 4 and d[0] > d[1] > d[2] > d[3]
    first, total = 1 - d[1] / d[0], 1 - d[3] / d[0]
    between = (first + total) / 2
    assert greedy_modifications(squat, template, margin=between).done
    whole = greedy_modifications(squat, template, margin=between, step_margin=1e-4, min_gain_m=0.0)
    assert not whole.done and len(whole.modifications) == 3
    assert 1 - whole.distances[-1] / whole.distances[0] >= between
    assert greedy_modifications(squat, template, margin=total * 1.01, step_margin=1e-4, min_gain_m=0.0).done


def test_rule_reasoner_takes_the_step_margin_as_an_option():
    backend = make_backend("rule", subgoal_margin=0.05, subgoal_step_margin=0.001)
    assert backend.subgoal_margin == 0.05 and backend.subgoal_step_margin == 0.001
    from pipeline.subgoal.search import STEP_MARGIN

    assert make_backend("rule").subgoal_step_margin is None  # each modification by the margin alone
    assert make_backend("rule", subgoal_step_margin=STEP_MARGIN).subgoal_step_margin == STEP_MARGIN


def test_modifications_of_clusters_that_do_not_exist_are_dropped_with_their_reason():
    """A reply may name a cluster list (a layer, the whole shape); a cluster outside 0..9 or an empty list is
    refused by the modification API, the rest of the reply is applied, and the form defaults to volume-kept."""
    clusters = clusters_of(shape_prior("column").cells())
    reply = json.dumps({"done": False, "modifications": [
        {"cluster": 12, "function": "thin", "direction": [1, 0, 0], "weight": 0.5},
        {"cluster": [], "function": "flatten", "direction": [0, 0, -1], "weight": 0.5},
        {"cluster": [0, 1, 2], "function": "flatten", "direction": [0, 0, -1], "weight": 0.5},
        {"cluster": 4, "function": "thin", "direction": [1, 0, 0], "weight": 0.5, "volume": "paper"}]})
    res = generate_subgoal("column", clusters, ScriptedBackend([reply], max_retries=0))
    assert res.ok and [m.indices for m in res.modifications] == [(0, 1, 2), (4,)]
    assert [m.volume for m in res.modifications] == ["kept", "paper"]
    reasons = [d["reason"] for d in res.dropped]
    assert len(reasons) == 2 and "outside" in reasons[0] and "empty" in reasons[1]
    paper = generate_subgoal("column", clusters, ScriptedBackend([reply], max_retries=0), SubgoalConfig(volume="paper"))
    assert [m.volume for m in paper.modifications] == ["paper", "paper"]
