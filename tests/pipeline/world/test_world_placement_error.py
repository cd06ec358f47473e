"""Ball placement error (WorldConfig.placement_error) and per-trial world overrides (TrialConfig.world)."""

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


def test_a_field_the_source_never_reads_does_not_make_another_trial():
    import json
    from dataclasses import asdict

    from pipeline.common.io import dumps
    from pipeline.runner import TrialConfig

    oracle = json.loads(dumps(asdict(TrialConfig(prompt="X", source="oracle", grasps="model"))))
    assert TrialConfig(prompt="X", source="oracle", grasps="rule").differences(oracle) == []
    assert TrialConfig(prompt="X", source="oracle", oracle_presses=3).differences(oracle) == ["oracle_presses"]
    pipe = {**oracle, "source": "pipeline"}
    assert TrialConfig(prompt="X", grasps="rule").differences(pipe) == ["grasps"]
    assert TrialConfig(prompt="X", grasps="model", oracle_presses=3).differences(pipe) == []
