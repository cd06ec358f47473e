"""The drag test that decides when two bodies of simulated clay are one piece (pipeline.world.coupling)."""

import pytest

from pipeline.world.config import load_preset
from pipeline.world.coupling import Drag, coupling_link, drag_test, link_from_sweep


def test_link_is_interpolated_where_the_coupling_falls_through_one_half():
    drags = [Drag(0.015, 0.002, 0.98), Drag(0.017, 0.004, 0.9), Drag(0.019, 0.006, 0.3), Drag(0.021, 0.008, 0.0)]
    # 0.9 at 4 mm, 0.3 at 6 mm: one half is two thirds of the way from 4 to 6 mm
    assert link_from_sweep(drags) == pytest.approx(0.004 + 0.002 * (0.4 / 0.6))
    assert link_from_sweep(list(reversed(drags))) == pytest.approx(link_from_sweep(drags))  # order does not matter
    assert link_from_sweep([Drag(0.015, 0.002, 0.2)]) == pytest.approx(0.002)  # apart already when touching
    assert link_from_sweep([Drag(0.015, 0.002, 0.9), Drag(0.02, 0.007, 0.8)]) == pytest.approx(0.007)  # never apart


def test_touching_balls_move_as_one_and_an_x_s_diagonal_neighbours_do_not():
    cfg = load_preset("ci")
    touching = drag_test(cfg, 0.015)
    diagonal = drag_test(cfg, 0.015 * 2 ** 0.5)  # centres of diagonal cells, as an X places them
    assert touching.share > 0.8
    assert diagonal.share < 0.2
    assert diagonal.gap > touching.gap + 0.004


def test_coupling_link_at_ci_lies_between_contact_and_the_diagonal_gap():
    cfg = load_preset("ci")
    link = coupling_link(cfg)
    # MPM couples clay a grid cell apart (5 mm at ci); an X's diagonal balls rest about 8 mm apart
    assert cfg.dx < link < 0.008
    assert coupling_link(load_preset("ci")) == link  # measured once per configuration


def test_sculpt_world_coupling_prints_the_sweep_and_the_link(capsys):
    import json

    from pipeline.cli.main import main

    assert main(["world", "coupling", "--preset", "ci"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["preset"] == "ci" and out["link_mm"] == pytest.approx(coupling_link(load_preset("ci")) * 1000, abs=1e-3)
    shares = [d["share"] for d in out["drags"]]
    assert shares[0] > 0.9 and shares[-1] < 0.1 and len(shares) == 9
