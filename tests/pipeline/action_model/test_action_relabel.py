"""Press tuples relabeled as the reasoner's flatten sub-goals (pipeline.action_model.relabel) and a press
model trained on them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.action_model import grasp_data as gd
from pipeline.action_model.relabel import as_flatten_subgoals, flatten_weight, press_flatten_weights
from pipeline.common.errors import InputError
from pipeline.geometry.modify import flatten
from repo_paths import TESTS_DATA

MIX = TESTS_DATA / "action_mix_sample"  # 32 tuples at ci: 30% small grasps, 40% presses


def _box(rng, top: float, floor: float = 0.01, n: int = 2000) -> np.ndarray:
    return np.c_[rng.uniform(-0.01, 0.01, (n, 2)), rng.uniform(floor, top, n)]


def test_the_weight_asks_the_lowering_the_press_made(rng):
    before = _box(rng, 0.03)  # 20 mm tall above its floor at 10 mm
    assert flatten_weight(before, _box(rng, 0.025)) == pytest.approx(0.5, abs=0.03)  # 3/4 of the height: w 0.5
    assert flatten_weight(before, before) == 0.0
    assert flatten_weight(before, _box(rng, 0.032)) == 0.0  # raised: asks nothing
    assert flatten_weight(before, _box(rng, 0.015)) == 1.0  # lowered past half: the most a flatten asks
    # the paper's flatten at the weight found lowers the top as far as the region after came down
    after = _box(rng, 0.024)
    w = flatten_weight(before, after)
    top = lambda c: np.quantile(c[:, 2], 0.9)  # noqa: E731
    assert top(flatten(before, w)) == pytest.approx(top(after), abs=2e-4)


def test_press_goals_become_the_state_with_the_selected_cluster_flattened():
    ds = gd.load_dataset(MIX)
    out = as_flatten_subgoals(ds)
    w = press_flatten_weights(ds)
    press = np.asarray(ds.kind) == "press"
    assert np.isnan(w[~press]).all() and np.isfinite(w[press]).all() and ((0 <= w[press]) & (w[press] <= 1)).all()
    assert np.median(w[press]) > 0  # the collected presses lowered their regions
    for i in np.flatnonzero(press):
        k = int(ds.selected[i])
        others = [j for j in range(ds.state_clusters.shape[1]) if j != k]
        np.testing.assert_array_equal(out.next_clusters[i, others], ds.state_clusters[i, others])
        np.testing.assert_allclose(out.next_clusters[i, k], flatten(ds.state_clusters[i, k], w[i]))
        assert out.next_selected[i] == k
    for i in np.flatnonzero(~press):  # grasps as collected
        np.testing.assert_array_equal(out.next_clusters[i], ds.next_clusters[i])
        assert out.next_selected[i] == ds.next_selected[i]
    np.testing.assert_array_equal(out.actions, ds.actions)
    assert ds.next_clusters is not out.next_clusters  # the loaded set is not changed


def test_a_press_model_trains_on_relabeled_goals_and_bad_goals_are_refused(tmp_path):
    from pipeline.action_model.train import ActionConfig, train_actions

    cfg = ActionConfig(data=str(MIX), representation="cluster", mode="end_to_end", primitive="press", goals="flatten")
    best = train_actions(cfg, tmp_path / "flat", debug=True, progress=False)
    assert best.exists()
    assert json.loads((tmp_path / "flat" / "config.json").read_text())["config"]["goals"] == "flatten"
    with pytest.raises(InputError) as e:
        train_actions(ActionConfig(data=str(MIX), primitive="press", goals="squashed"), tmp_path / "bad", debug=True,
                      progress=False)
    assert e.value.field == "goals" and "squashed" in str(e.value)


def test_a_run_folder_from_before_the_goals_setting_resumes(tmp_path):
    from pipeline.action_model.train import ActionConfig, train_actions

    cfg = ActionConfig(data=str(MIX), representation="cluster", mode="end_to_end", primitive="press")
    train_actions(cfg, tmp_path / "r", debug=True, progress=False)
    path = tmp_path / "r" / "config.json"
    blob = json.loads(path.read_text())
    blob["config"].pop("goals")
    path.write_text(json.dumps(blob))
    train_actions(cfg, tmp_path / "r", resume=True, debug=True, progress=False)  # the default: the same run
    path.write_text(json.dumps(blob))
    with pytest.raises(InputError, match="goals"):
        train_actions(ActionConfig(**{**cfg.__dict__, "goals": "flatten"}), tmp_path / "r", resume=True, debug=True,
                      progress=False)
