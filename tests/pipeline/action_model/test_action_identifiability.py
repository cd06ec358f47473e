"""The geometric reference of how well before/after clouds determine a grasp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.action_model.identifiability import (
    VIEWS, Identifiability, assess, reachable_ratio, rz_by_extent_loss, rz_by_width_loss, wrapped_rz_error)
from pipeline.action_model.toy import toy_squeeze
from pipeline.world.base import Grasp
from repo_paths import TESTS_DATA


def _cylinder(rng, n=4000, r=0.015, h=0.02):
    t, rr = rng.uniform(0, 2 * math.pi, n), r * np.sqrt(rng.uniform(0, 1, n))
    return np.stack([rr * np.cos(t), rr * np.sin(t), rng.uniform(0, h, n)], 1)


def test_width_loss_finds_the_squeeze_direction_of_a_round_lump():
    rng = np.random.default_rng(0)
    lump = _cylinder(rng)
    for rz in (-1.2, 0.0, 0.7):
        squeezed = toy_squeeze(lump, Grasp(0.0, 0.0, 0.01, rz, 0.018))
        est = rz_by_width_loss(lump, squeezed, np.array([0.0, 0.0, 0.01]))
        assert abs(wrapped_rz_error(est, rz)) <= math.radians(5)


def test_wrapped_error_ignores_the_sign_of_the_closing_axis():
    assert abs(wrapped_rz_error(math.pi / 2 - 0.01, -math.pi / 2 + 0.01)) < 0.03
    assert abs(wrapped_rz_error(0.3, 0.1) - 0.2) < 1e-12


class _Pairs:
    """A duck-typed grasp set: whole clay before/after and the (T, 5) physical actions."""

    def __init__(self, states, goals, actions):
        self.states, self.goals, self.actions = states, goals, np.asarray(actions)

    def full_pairs(self):
        return zip(self.states, self.goals)


def test_clean_squeezes_are_identified_and_noise_hides_them():
    rng = np.random.default_rng(1)
    states, goals, actions = [], [], []
    for _ in range(30):
        lump = _cylinder(rng)
        g = Grasp(0.0, 0.0, 0.01, float(rng.uniform(-1.25, 1.25)), float(rng.uniform(0.01, 0.025)))
        states.append(lump)
        goals.append(toy_squeeze(lump, g))
        actions.append(g.as_array())
    clean = assess(_Pairs(states, goals, actions))
    assert clean.tuples == 30 and clean.rz_error_deg_median < 5
    assert clean.rz_mse < 0.1 * clean.rz_mse_of_mean and clean.d_mse < clean.d_mse_of_mean
    noisy = assess(_Pairs(states, [g + rng.normal(0, 0.004, g.shape) for g in goals], actions))
    assert noisy.rz_error_deg_median > clean.rz_error_deg_median


class _ClusterPairs(_Pairs):
    """A grasp set collected with d a fraction of the selected cluster's extent (width_of='cluster')."""

    def __init__(self, states, goals, actions, clusters_after):
        super().__init__(states, goals, actions)
        self.config = type("Cfg", (), {"width_of": "cluster"})()
        self.clusters_after = clusters_after

    def selected_pairs(self):
        return None, self.clusters_after


def test_d_is_read_from_the_cluster_when_the_collection_measured_it_there():
    rng = np.random.default_rng(2)
    states, goals, actions, after = [], [], [], []
    for _ in range(20):
        lump = _cylinder(rng)
        g = Grasp(0.0, 0.0, 0.01, float(rng.uniform(-1.2, 1.2)), float(rng.uniform(0.012, 0.026)))
        squeezed = toy_squeeze(lump, g)
        # the whole clay also holds a far-away lump along x the cluster does not: the clay's width sees it
        far = lump + np.array([0.05, 0.0, 0.0])
        states.append(np.concatenate([lump, far]))
        goals.append(np.concatenate([squeezed, far]))
        actions.append(g.as_array())
        after.append(squeezed)
    by_cluster = assess(_ClusterPairs(states, goals, actions, after))
    by_clay = assess(_Pairs(states, goals, actions))
    assert by_cluster.width_after_minus_d_mm_rms < 2.0  # the squeezed cluster is about d wide
    assert by_cluster.d_mse < by_clay.d_mse


def test_cli_prints_the_reference_and_refuses_bad_input(capsys):
    import json

    from pipeline.cli.main import main

    sample = str(TESTS_DATA / "action_sample")
    assert main(["train", "identifiability", "--data", sample, "--split", "test"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["split"] == "test" and out["tuples"] > 0 and 0 <= out["rz_mse"] and 0 <= out["rz_error_deg_median"] <= 90
    assert main(["train", "identifiability", "--data", sample, "--every", "0"]) == 2
    assert "every" in capsys.readouterr().err


def test_extent_loss_finds_the_squeeze_direction_without_the_grasp_point():
    rng = np.random.default_rng(3)
    lump = _cylinder(rng)
    for rz in (-0.9, 0.2, 1.3):
        squeezed = toy_squeeze(lump, Grasp(0.002, -0.001, 0.01, rz, 0.016))
        assert abs(wrapped_rz_error(rz_by_extent_loss(lump, squeezed), rz)) <= math.radians(10)


def test_the_region_view_reads_the_goal_experiments_same_region():
    from pipeline.action_model.evaluate import region_points

    clusters = np.zeros((2, 4, 3))
    clusters[1, :, 0] = 0.1  # centroids at x = 0 and x = 0.1
    after = np.array([[0.01, 0, 0], [0.04, 0, 0], [0.06, 0, 0], [0.12, 0, 0]], dtype=float)
    np.testing.assert_allclose(region_points(after, clusters.mean(1), 1)[:, 0], [0.06, 0.12])
    # the clay left the region entirely: the whole clay (evaluate.region_points' contract)
    np.testing.assert_allclose(region_points(after[3:], clusters.mean(1), 0), after[3:])


def test_views_of_a_collected_set_and_the_state_alone_on_d():
    from pipeline.action_model.grasp_data import load_dataset

    ds = load_dataset(TESTS_DATA / "action_sample").of_primitive("grasp")
    refs = {v: assess(ds, view=v) for v in VIEWS}
    for v, r in refs.items():
        assert r.view == v and r.tuples == len(ds) and 0 <= r.rz_error_deg_median <= 90
        assert r.d_mse_from_size is not None and r.d_mse_from_size <= r.d_mse_of_mean + 1e-12  # a line with a slope
    with pytest.raises(ValueError, match="unknown view"):
        assess(ds, view="grid")
    with pytest.raises(ValueError, match="needs a grasp set with clusters"):
        assess(_Pairs([], [], np.zeros((0, 5))), view="cluster")


def test_reachable_ratio_is_random_over_the_mean_of_the_five_dimensions():
    ref = Identifiability(tuples=10, rz_error_deg_median=0, rz_error_deg_rms=0, rz_mse=0.05, rz_mse_of_mean=0.2,
                          width_after_minus_d_mm_median=0, width_after_minus_d_mm_rms=0, d_mse=0.04,
                          d_mse_of_mean=0.03, d_mse_from_size=0.02)
    # x, y, z 0.01 together, rz 0.05, the best d estimate 0.02: the mean 0.016
    assert reachable_ratio(0.56, (0.002, 0.003, 0.005), ref) == pytest.approx(0.56 / 0.016)
    ref.d_mse_from_size = None
    assert reachable_ratio(0.56, (0.002, 0.003, 0.005), ref) == pytest.approx(0.56 / 0.018)


def test_cli_views_and_the_ratio_from_a_table(tmp_path, capsys):
    import json

    from pipeline.cli.main import main

    sample = str(TESTS_DATA / "action_sample")
    results = tmp_path / "results.json"
    results.write_text(json.dumps({"mse": [
        {"seed": 0, "representation": "-", "model": "random", "test_mse": 0.5, "test_mse_dims": [0.5] * 5},
        {"seed": 0, "representation": "cluster", "model": "frozen", "test_mse": 0.04,
         "test_mse_dims": [0.002, 0.003, 0.005, 0.16, 0.03]}]}))
    assert main(["train", "identifiability", "--data", sample, "--view", "cluster", "--results", str(results)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["view"] == "cluster" and out["learned_xyz_mse"] == [0.002, 0.003, 0.005]
    best_d = min(out["d_mse"], out["d_mse_from_size"], out["d_mse_of_mean"])
    assert out["reachable_ratio"] == pytest.approx(0.5 / ((0.01 + out["rz_mse"] + best_d) / 5))
    results.write_text(json.dumps({"mse": []}))
    assert main(["train", "identifiability", "--data", sample, "--results", str(results)]) == 2
    assert str(results) in capsys.readouterr().err
