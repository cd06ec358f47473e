"""The pipeline's effect model (pipeline.subgoal.effect_model) and the widened squeeze it chooses among
(pipeline.subgoal.grasp_check.squeeze_whole_run)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.subgoal.effect_model import EffectModel, visible_surface
from pipeline.subgoal.grasp_check import squeeze_whole_run, swept_extent
from pipeline.world.base import Grasp, Press


def _lattice(n=10, step=0.002) -> np.ndarray:
    ax = (np.arange(n) + 0.5) * step
    X, Y, Z = np.meshgrid(ax - n * step / 2, ax - n * step / 2, ax, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)


def test_the_visible_surface_is_the_outer_layer_without_the_face_on_the_table():
    pts = _lattice()
    surf = visible_surface(pts, 0.002)
    lo, hi = pts.min(0), pts.max(0)
    on_side = (np.isclose(surf[:, 0], lo[0]) | np.isclose(surf[:, 0], hi[0]) | np.isclose(surf[:, 1], lo[1])
               | np.isclose(surf[:, 1], hi[1]) | np.isclose(surf[:, 2], hi[2]))
    assert on_side.all()  # no inside point
    assert len(surf) == 10 * 10 * 10 - 8 * 8 * 9  # top and four sides; the bottom layer's inside is hidden


def _ball_surface(rng, centre=(0.0, 0.0, 0.0075), r=0.0075, n=3000) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = np.asarray(centre) + r * v
    return p[p[:, 2] > 0.002]  # the cameras do not see under the ball


@pytest.fixture(scope="module")
def ball_model():
    from pipeline.world.config import load_preset

    cfg = load_preset("ci")
    model = EffectModel(cfg, cfg.particles_per_ball, seed=0)
    assert model.load(_ball_surface(np.random.default_rng(0)), step=0)
    return model


def test_the_model_holds_the_clay_placed_and_a_press_lowers_it(ball_model):
    m = ball_model
    start = m._snap["state"]["x"].copy()
    assert len(start) == m.n and 0.011 < start[:, 2].max() < 0.018  # a 15 mm ball's worth, settled
    after = m.predict(Press(0.0, 0.0, 0.008, 0.0))
    top = lambda p: float(np.quantile(p[:, 2], 0.95))  # noqa: E731
    assert top(after) < top(start) - 0.002  # pressed lower ...
    assert np.ptp(after[:, 0]) > np.ptp(start[:, 0])  # ... and spread: the clay keeps its volume
    assert np.array_equal(m._snap["state"]["x"], start)  # the model is back where it was
    again = m.predict(Press(0.0, 0.0, 0.008, 0.0))
    assert np.array_equal(after, again)  # deterministic


def test_a_press_down_to_a_flat_target_scores_a_gain_and_one_above_the_clay_none(ball_model):
    m = ball_model
    rng = np.random.default_rng(1)
    flat = np.column_stack([rng.uniform(-0.02, 0.02, 2000), rng.uniform(-0.008, 0.008, 2000), np.full(2000, 0.007)])
    pressed = m.score(Press(0.0, 0.0, 0.007, 0.0), flat)
    above = m.score(Press(0.0, 0.0, 0.03, 0.0), flat)
    assert pressed.gain > 0.05
    assert above.gain == pytest.approx(0.0, abs=0.01)
    assert pressed.to_dict()["before_mm"] == pytest.approx(above.to_dict()["before_mm"])


def test_the_solid_score_compares_the_whole_clay_with_a_solid_target(ball_model):
    """score_solid: all the model's particles against a solid cloud; a slab of the ball's volume is reached by
    pressing the ball down to the slab's height, not by a press above the clay."""
    m = ball_model
    rng = np.random.default_rng(2)
    volume = m.volume
    h = 0.006  # a slab 6 mm high with the ball's volume: square of side sqrt(V / h)
    side = float(np.sqrt(volume / h))
    slab = np.column_stack([rng.uniform(-side / 2, side / 2, 3000), rng.uniform(-side / 2, side / 2, 3000),
                            rng.uniform(0.0, h, 3000)])
    pressed = m.score_solid(Press(0.0, 0.0, h, 0.0), slab)
    above = m.score_solid(Press(0.0, 0.0, 0.03, 0.0), slab)
    assert pressed.gain > 0.1 and above.gain == pytest.approx(0.0, abs=0.01)
    assert pressed.before == pytest.approx(above.before)
    assert m.particles.shape == (m.n, 3)


def test_no_clay_seen_leaves_the_model_unavailable():
    from pipeline.world.config import load_preset

    cfg = load_preset("ci")
    m = EffectModel(cfg, cfg.particles_per_ball, seed=0)
    assert not m.load(np.zeros((0, 3)), step=3)
    assert not m.ready and m.loaded_step == 3 and m.filled_share == 0.0


def test_a_squeeze_of_one_flank_widens_to_the_whole_run_the_plates_sweep():
    rng = np.random.default_rng(0)
    layer = np.column_stack([rng.uniform(-0.02, 0.02, 4000), rng.uniform(-0.005, 0.005, 4000),
                             rng.uniform(0.0, 0.015, 4000)])
    flank = layer[layer[:, 0] > 0.008]
    g = Grasp(x=float(flank[:, 0].mean()), y=0.0, z=0.0075, rz=0.0, d=0.008)
    whole = squeeze_whole_run(g, flank, layer)
    run = swept_extent(layer, g)
    assert whole is not None
    assert whole.x == pytest.approx(g.x + 0.5 * (run[0] + run[1]), abs=1e-9) and abs(whole.x) < 0.002
    assert whole.rz == g.rz and whole.z == g.z
    share = g.d / np.ptp(flank[:, 0] - g.x)
    assert whole.d == pytest.approx(np.clip(share, 0.6, 0.95) * (run[1] - run[0]))
    # a cluster that is the whole run between the plates: the grasp is already that squeeze
    assert squeeze_whole_run(Grasp(0.0, 0.0, 0.0075, 0.0, 0.03), layer, layer) is None
    assert squeeze_whole_run(g, flank, None) is None
