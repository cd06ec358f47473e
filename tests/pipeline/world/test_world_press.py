"""The press primitive at the ci preset: lower and wider clay, volume kept, refusals before any motion,
and a world without the capability refusing every press."""

import math

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world import gripper
from pipeline.world.actions import execute, from_record, record_of
from pipeline.world.base import ClayWorld, Grasp, Press, make_world


@pytest.fixture(scope="module")
def ball():
    world = make_world("sim", preset="ci", seed=0)
    world.place_ball((2, 2, 0))
    return world, world.snapshot()


def test_press_makes_a_ball_lower_and_wider_and_keeps_its_volume(ball):
    world, snap = ball
    world.restore(snap)
    before = world.particles()
    world.press(Press(0.0, 0.0, 0.007, 0.0))
    after = world.particles()
    assert before[:, 2].max() > 0.013  # a 1.5 cm ball
    assert after[:, 2].max() < 0.0085  # down to about the pad's height (7 mm)
    for axis in (0, 1):  # wider in both horizontal directions
        assert np.ptp(after[:, axis]) > np.ptp(before[:, axis]) + 0.003
    assert abs(world.volume() / world.rest_volume() - 1.0) < 0.02  # plastic flow keeps the volume
    world.solver.run(round(0.1 / world.config.dt))  # stays pressed (plastic, not elastic)
    assert world.particles()[:, 2].max() < 0.0085
    rec = world.last_action
    assert rec["kind"] == "press" and rec["contact"] and rec["phases"] == ["descend", "hold", "lift", "settle"]
    assert rec["substeps"] > 0 and rec["press"] == Press(0.0, 0.0, 0.007, 0.0).to_dict()


def test_press_above_the_clay_touches_nothing(ball):
    world, snap = ball
    world.restore(snap)
    before, steps = world.particles(), world.substeps_run
    world.press(Press(0.0, 0.0, 0.03, 0.0))  # pads stop 3 cm up: the ball is 1.5 cm
    assert not world.last_action["contact"] and world.substeps_run == steps
    assert np.array_equal(world.particles(), before)
    world.press(Press(0.05, 0.05, 0.003, 0.0))  # beside the clay
    assert not world.last_action["contact"]


@pytest.mark.parametrize("bad, field", [(dict(z=0.002), "z"), (dict(z=-0.01), "z"), (dict(x=0.07), "x"),
                                        (dict(rz=math.pi / 2), "rz"), (dict(y=float("nan")), "y")])
def test_press_out_of_bounds_is_refused_before_any_motion(ball, bad, field):
    world, snap = ball
    world.restore(snap)
    kw = {"x": 0.0, "y": 0.0, "z": 0.006, "rz": 0.0, **bad}
    steps, before = world.substeps_run, world.particles()
    with pytest.raises(InputError) as e:
        world.press(Press(**kw))
    assert f"field '{field}'" in str(e.value)
    assert world.substeps_run == steps and np.array_equal(world.particles(), before)


def test_pad_footprint_turns_with_rz():
    cfg = make_world("sim", preset="ci", seed=0).config
    ha, hb, _ = gripper.pad_half_extents(cfg)
    assert ha < hb and 2 * ha >= 3 * cfg.dx - 1e-12  # narrow along the closing axis, three cells at least
    pts = np.array([[ha * 0.9, 0.0, 0.0], [0.0, hb * 0.9, 0.0], [ha * 1.5, 0.0, 0.0]])
    assert gripper.under_pad(Press(0.0, 0.0, 0.005, 0.0), cfg, pts, 0.0).tolist() == [True, True, False]
    turned = gripper.under_pad(Press(0.0, 0.0, 0.005, math.pi / 4), cfg, pts @ np.array(
        [[math.cos(math.pi / 4), math.sin(math.pi / 4), 0], [-math.sin(math.pi / 4), math.cos(math.pi / 4), 0],
         [0, 0, 1]]), 0.0)
    assert turned.tolist() == [True, True, False]


class GraspOnlyWorld(ClayWorld):
    """A world that can grasp but not press (as a robot without the capability declares)."""

    def observe(self):
        raise NotImplementedError

    def place_ball(self, cell):
        pass

    def grasp(self, action):
        self.grasped = action

    def render(self, cameras=("top", "iso"), px=224):
        return {}


def test_a_world_that_cannot_press_refuses_every_press():
    world = GraspOnlyWorld()
    assert not world.can_press and not world.replayable
    with pytest.raises(InputError, match="cannot press"):
        world.press(Press(0.0, 0.0, 0.006, 0.0))
    execute(world, record_of(Grasp(0.0, 0.0, 0.01, 0.0, 0.01)))  # grasps go through the same records
    assert world.grasped == Grasp(0.0, 0.0, 0.01, 0.0, 0.01)


def test_action_records_round_trip_and_bad_records_name_the_field():
    for a in (Grasp(0.01, -0.01, 0.012, 0.3, 0.02), Press(0.0, 0.01, 0.004, -0.5)):
        assert from_record(record_of(a)) == a
    assert from_record({"kind": "place", "cell": [1, 2, 0]}) == (1, 2, 0)
    with pytest.raises(InputError, match="field 'kind'"):
        from_record({"kind": "poke"}, where="steps/0004/action.json")
    with pytest.raises(InputError, match="steps/0004/action.json: field 'press'"):
        from_record({"kind": "press", "press": {"x": 0, "y": 0, "z": 0.01}}, where="steps/0004/action.json")


def test_unknown_world_name_lists_the_registered_ones():
    with pytest.raises(InputError, match="unknown clay world 'robot-x'. Available: sim"):
        make_world("robot-x", preset="ci")
