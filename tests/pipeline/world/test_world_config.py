"""World presets: every preset file loads, validates and is sized as DESIGN/issue 2 say; bad input is refused."""

import json

import pytest

from pipeline.common.errors import InputError
from pipeline.world.config import PRESET_DIR, WorldConfig, config_from_dict, load_preset, preset_names
from pipeline.world.taichi_runtime import ensure_taichi


@pytest.mark.parametrize("name", preset_names())
def test_every_preset_loads_and_is_stable(name):
    cfg = load_preset(name)
    assert cfg.name == name
    assert cfg.dt * cfg.material.wave_speed() / cfg.dx <= 0.6  # CFL
    assert cfg.domain_size >= 0.12 and cfg.origin[2] == pytest.approx(-cfg.boundary_cells * cfg.dx)
    # a round trip through a plain dict (a trial.json's config) gives the same config
    assert config_from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_preset_sizes_follow_the_issue():
    ci, default, fine = load_preset("ci"), load_preset("default"), load_preset("fine")
    assert ci.grid_n == 32 and 10 * ci.particles_per_ball <= 2000 <= 20 * ci.particles_per_ball
    assert default.grid_n == 48 and 15 * default.particles_per_ball >= 5000
    assert fine.grid_n > default.grid_n and fine.particles_per_ball > default.particles_per_ball
    assert ci.material == default.material == fine.material  # same clay; only resolution differs


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(InputError, match="ci.*default.*fine"):
        load_preset("fast")


def test_a_typo_in_a_preset_key_is_refused(tmp_path):
    data = json.loads((PRESET_DIR / "ci.json").read_text())
    data["gird_n"] = 40
    with pytest.raises(InputError, match="gird_n"):
        config_from_dict(data)


@pytest.mark.parametrize("override, field", [({"material.return_mapping": "svd"}, "return_mapping"),
                                             ({"material.poisson_ratio": 0.5}, "poisson_ratio"),
                                             ({"grid_n": 4}, "grid_n"),
                                             ({"dt": 0.002}, "dt")])
def test_bad_values_are_refused_naming_the_field(override, field):
    with pytest.raises(InputError, match=field):
        load_preset("ci", override)


def test_taichi_arch_is_checked():
    with pytest.raises(InputError, match="cpu"):
        ensure_taichi("tpu")
    assert WorldConfig().arch == "cpu"
