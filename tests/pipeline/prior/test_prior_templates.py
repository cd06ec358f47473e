"""The template prior: every template draws a fitting, standing shape; modifiers change it; prompts
match by exact name without the model and by all-MiniLM-L6-v2 embeddings otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.prior import PRIORS, make_prior, shape_prior, voxelize
from pipeline.prior.modifiers import MODIFIERS, apply_modifiers
from pipeline.prior.shapes import TEMPLATES
from pipeline.prior.templates import TemplatePrior, draw
from pipeline.world.base import CELL_SIZE

PAPER = ["x", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery"]


def _supported(occ: np.ndarray) -> bool:
    return bool(np.all(~occ[:, :, 1:] | occ[:, :, :-1]))


def test_library_has_the_paper_shapes_and_twelve_more():
    assert set(PAPER) <= set(TEMPLATES)
    assert len(TEMPLATES) >= 20


@pytest.mark.parametrize("name", sorted(TEMPLATES))
@pytest.mark.parametrize("mods", [[], ["tall"], ["thin"], ["small"], ["big", "wide"]], ids=str)
def test_every_template_fits_the_grid_and_stands(name, mods):
    t = TEMPLATES[name]
    cloud, occ = draw(t, apply_modifiers(t.defaults, mods, t.limits))
    assert cloud.dtype == np.float32 and cloud.ndim == 2 and cloud.shape[1] == 3 and len(cloud) >= 50
    half = 2.5 * CELL_SIZE + 1e-6
    assert np.all(np.abs(cloud[:, :2]) <= half) and cloud[:, 2].min() >= 0 and cloud[:, 2].max() <= 5 * CELL_SIZE + 1e-6
    assert occ.shape == (5, 5, 5) and occ.dtype == bool and occ.sum() >= 1
    assert _supported(occ), "every occupied cell above the table rests on an occupied cell"
    # the dense cloud and the occupancy agree: each occupied cell holds points
    assert not np.any(occ & ~voxelize(cloud, min_fraction=1e-9))


def test_exact_names_and_aliases_skip_the_model(monkeypatch):
    from pipeline.prior import embedding

    monkeypatch.setattr(embedding, "load_model", lambda: (_ for _ in ()).throw(AssertionError("model loaded")))
    prior = TemplatePrior()
    for prompt, name in [("X", "x"), ("a line", "line"), ("A pyramid shape made of clay.", "pyramid"),
                         ("an aeroplane", "airplane"), ("a tall thin vase", "pottery"), ("the letter T", "letter_t")]:
        assert prior.match(prompt) == (name, 1.0)


def test_six_line_variants_differ_from_each_other():
    variants = ["a long line", "a short line", "a thick line", "a thin line", "a curved line", "a tall line"]
    occ = {v: shape_prior(v).occupancy.tobytes() for v in variants}
    assert len(set(occ.values())) == 6
    assert shape_prior("a tall line").occupancy[:, :, 1].any() and not shape_prior("line").occupancy[:, :, 1].any()
    assert shape_prior("a curved line").params["curvature"] == 1.0


def test_a_long_line_is_one_row_along_x():
    from pipeline.geometry.pieces import count_pieces
    from pipeline.world.balls import sample_ball
    from pipeline.world.base import cell_center

    cells = shape_prior("a long line").cells()
    assert len(cells) == 5 and {c[1] for c in cells} == {2} and sorted(c[0] for c in cells) == [0, 1, 2, 3, 4]
    rng = np.random.default_rng(0)
    balls = np.concatenate([sample_ball(rng, 300) + cell_center(c) for c in cells])
    assert count_pieces(balls, 0.0033) == 1  # its balls touch: one piece once placed


def test_a_thin_line_keeps_the_cells_and_its_goal_is_thinner():
    from pipeline.prior.goal import smooth_goal

    line, thin = shape_prior("a line"), shape_prior("a thin line")
    assert thin.cells() == line.cells() and thin.params["thickness"] == 0.5 * line.params["thickness"]
    w_line = np.ptp(smooth_goal(line, line.cells()).cloud[:, 1])
    w_thin = np.ptp(smooth_goal(thin, thin.cells()).cloud[:, 1])
    assert w_thin < 0.7 * w_line  # the same clay, half as thick in the shape: measurably thinner


@pytest.mark.parametrize("prompt, mod", [("a slim line", "thin"), ("an elongated line", "long"),
                                         ("a wiggly line", "curved"), ("a towering column", "tall")])
def test_synonyms_mean_their_modifier(prompt, mod):
    from pipeline.prior.modifiers import find_modifiers

    assert find_modifiers(prompt) == [mod]
    plain = prompt.split()[-1]
    assert shape_prior(prompt).name == plain and shape_prior(prompt).cells() == shape_prior(f"a {mod} {plain}").cells()


def test_modifiers_change_parameters_and_are_clipped():
    d = TEMPLATES["column"].defaults
    assert apply_modifiers(d, ["tall"])["height"] == 5.0  # 8 cells asked, clipped to the grid
    assert apply_modifiers(d, ["short"])["height"] < d["height"]  # fallback: a short column is low
    assert apply_modifiers(d, ["thin"])["radius"] < d["radius"]
    assert shape_prior("a short column").occupancy.sum() < shape_prior("column").occupancy.sum()
    assert {"tall", "thin", "wide", "curved", "short", "thick", "long", "small", "big"} <= set(MODIFIERS)


def test_prior_result_fields_and_registry():
    r = shape_prior("chair")
    assert r.name == "chair" and r.backend == "templates" and r.score == 1.0
    cells = r.cells()
    assert cells == sorted(cells, key=lambda c: (c[2], c[0], c[1]))
    assert r.describe()["cells"] == cells
    assert set(PRIORS.names()) == {"templates", "point_e"}
    with pytest.raises(InputError, match="Available: point_e, templates"):
        make_prior("dreamfusion")
    with pytest.raises(InputError):
        TemplatePrior().match("   ")


@pytest.fixture(scope="session")
def embedder():
    from pipeline.prior import embedding

    embedding.load_model()
    return embedding


def test_embedding_match_for_unlisted_prompts(embedder):
    prior = TemplatePrior()
    for prompt, name in [("a jet plane flying", "airplane"), ("a seat to sit on", "chair"),
                         ("a round donut ring", "ring"), ("a spiral staircase", "stairs")]:
        got, score = prior.match(prompt)
        assert got == name and 0 < score < 1
    vec = embedder.embed_cached(prior._texts)
    assert vec.shape == (len(prior._texts), 384) and len(prior._texts) > len(TEMPLATES) and np.allclose(np.linalg.norm(vec, axis=1), 1, atol=1e-4)
    assert embedder.embed_cached(prior._texts) is vec  # cached


def test_point_e_prior_when_available():
    from pipeline.prior import point_e_prior

    ok, why = point_e_prior.available()
    if not ok:
        pytest.skip(f"point_e prior not runnable here: {why}")
    r = make_prior("point_e")("a chair", seed=0)
    assert r.occupancy.shape == (5, 5, 5) and r.occupancy.any()
