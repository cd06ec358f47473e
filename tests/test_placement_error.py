"""Ball placement error (WorldConfig.placement_error) and per-trial world overrides."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world.base import cell_center
from pipeline.world.config import load_preset


def _drops(err: float, seed: int, cells) -> np.ndarray:
    from pipeline.world.sim import SimWorld

    w = SimWorld(load_preset("ci", {"placement_error": err}), seed=seed)
    for c in cells:
        w.place_ball(c)
    return np.array([b["drop_centre"] for b in w.balls])


CELLS = [(1, 2, 0), (2, 2, 0), (3, 2, 0)]


def test_balls_land_off_centre_by_the_placement_error_and_reproducibly():
    exact = _drops(0.0, 0, CELLS)
    centres = np.array([cell_center(c) for c in CELLS])
    assert np.allclose(exact[:, :2], centres[:, :2], atol=1e-5)
    noisy = _drops(0.002, 0, CELLS)
    off = np.linalg.norm(noisy[:, :2] - centres[:, :2], axis=1)
    assert (off > 1e-4).all() and (off <= 2 * np.sqrt(2) * 0.002 + 1e-5).all()  # cut at 2 std per axis
    assert np.allclose(noisy, _drops(0.002, 0, CELLS))  # the same seed, the same landing points
    assert not np.allclose(noisy[:, :2], _drops(0.002, 1, CELLS)[:, :2])


@pytest.mark.parametrize("value", [-0.001, 0.01])
def test_placement_error_out_of_range_is_refused_naming_the_field(value):
    with pytest.raises(InputError, match="placement_error"):
        load_preset("ci", {"placement_error": value})


def test_trial_world_overrides_are_checked_and_compare_with_older_trials():
    import json
    from dataclasses import asdict

    from pipeline.common.io import dumps
    from pipeline.runner import TrialConfig

    def stored(c: TrialConfig) -> dict:  # the JSON form a trial.json holds
        return json.loads(dumps(asdict(c)))

    with pytest.raises(InputError, match="placement_errr|unknown"):
        TrialConfig(prompt="X", source="oracle", world={"placement_errr": 0.001}).validate()
    cfg = TrialConfig(prompt="X", source="oracle", world={"placement_error": 0.001}).validate()
    assert cfg.differences(stored(cfg)) == []
    old = {k: v for k, v in stored(TrialConfig(prompt="X", source="oracle")).items() if k != "world"}
    assert TrialConfig(prompt="X", source="oracle").differences(old) == []  # written before the field existed
    assert cfg.differences(old) == ["world"]


def test_batch_workers_trial_count_is_checked():
    from pipeline.runner.batch import BatchConfig, grid

    with pytest.raises(InputError, match="trials_per_worker"):
        BatchConfig(trials=grid(["X"], [0], ["oracle"]), trials_per_worker=0).validate()
    cfg = BatchConfig(trials=grid(["X"], [0], ["oracle"]), world={"placement_error": 0.001})
    assert cfg.trial_config(cfg.trials[0]).world == {"placement_error": 0.001}


def test_oracle_candidates_squeeze_gently():
    """Every candidate closes to at most 85% of the clay's local width: the coarse shape is near its goal."""
    from pipeline.action_model.grasp_data import local_width
    from pipeline.common.seeding import make_rng
    from pipeline.runner.oracle import candidate_grasps

    rng = np.random.default_rng(0)
    clay = rng.uniform([-0.02, -0.008, 0.0], [0.02, 0.008, 0.015], size=(800, 3))
    goal = rng.uniform([-0.015, -0.006, 0.0], [0.015, 0.006, 0.015], size=(400, 3))
    cands = candidate_grasps(clay, goal, 12, {"z_min": 0.002, "d_max": 0.06}, make_rng(0, "t"))
    assert len(cands) == 12
    for g in cands:
        assert g.d <= 0.85 * local_width(clay, np.array([g.x, g.y, g.z]), g.rz) + 1e-9


def test_worker_chunks_keep_every_worker_busy_and_every_job_once():
    from pipeline.runner.batch import worker_chunks

    jobs = list(range(10))
    for workers, per in [(1, 4), (2, 4), (2, 1), (3, 100), (16, 4)]:
        chunks = worker_chunks(jobs, workers, per)
        assert sorted(j for c in chunks for j in c) == jobs
        assert max(len(c) for c in chunks) <= per
        assert len(chunks) >= min(workers, len(jobs))
    assert worker_chunks(list(range(4)), 2, 4) == [[0, 2], [1, 3]]
    assert worker_chunks([], 2, 4) == []
