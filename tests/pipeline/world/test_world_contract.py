"""Every registered clay world honours the ClayWorld contract (generated from the registry)."""

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.world.base import WORLDS, Capture, ClayWorld, Grasp, make_world


@pytest.mark.parametrize("name", WORLDS.names())
def test_world_places_grasps_and_observes(name):
    world = make_world(name, preset="ci", seed=0)
    assert isinstance(world, ClayWorld)
    world.place_ball((2, 2, 0))
    world.place_ball((3, 2, 0))
    world.grasp(Grasp(0.0075, 0.0, 0.01, 0.0, 0.015))
    with pytest.raises(InputError):
        world.place_ball((5, 0, 0))
    cap = world.observe()
    assert isinstance(cap, Capture) and len(cap.points) > 1000
    assert cap.colors.min() >= 0 and cap.colors.max() <= 1
    # the capture sees clay where the clay is: points above the table near the two balls
    clay_like = cap.points[(cap.points[:, 2] > 0.004) & (np.abs(cap.points[:, 1]) < 0.02)
                           & (np.abs(cap.points[:, 0] - 0.0075) < 0.03)]
    assert len(clay_like) > 50
