"""The clay world: the interface a simulator or a real robot implements, and the simulator."""

from .base import (
    ACTION_BOUNDS,
    CELL_SIZE,
    GRID_CELLS,
    BALL_DIAMETER,
    WORLDS,
    Capture,
    ClayWorld,
    Grasp,
    PRESS_BOUNDS,
    Press,
    cell_center,
    check_cell,
    make_world,
)

__all__ = [
    "ACTION_BOUNDS", "CELL_SIZE", "GRID_CELLS", "BALL_DIAMETER", "Capture", "ClayWorld", "Grasp", "Press", "PRESS_BOUNDS",
    "cell_center", "check_cell", "WORLDS", "make_world",
]
