"""The oracle's lookahead: where no single action lowers its objective, a sequence through a worse state
(a squeeze that raises the clay, then the press that sends it along) is found from the best first actions."""

import numpy as np

from pipeline.runner.oracle import _search, lookahead
from pipeline.world.base import Grasp, Press

SQUEEZE = Grasp(0.0, 0.0, 0.01, 0.0, 0.01)
OTHER = Grasp(0.01, 0.0, 0.01, 0.0, 0.01)
PRESS = Press(0.0, 0.0, 0.005, 0.0)


class ToyWorld:
    """A world whose state is a number: the objective. A squeeze raises it by 1 (by 2 for OTHER), a press
    after the squeeze lowers it by 3, a press before any squeeze raises it by 1."""

    def __init__(self):
        self.value, self.squeezed = 10.0, False

    def particles(self):
        return np.full((1, 3), self.value)

    def snapshot(self):
        return (self.value, self.squeezed)

    def restore(self, snap):
        self.value, self.squeezed = snap

    def grasp(self, g):
        self.value += 1.0 if g == SQUEEZE else 2.0
        self.squeezed = True

    def press(self, p):
        self.value += -3.0 if self.squeezed else 1.0


def objective(particles):
    return float(particles[0, 0])


def test_greedy_finds_nothing_and_the_lookahead_finds_squeeze_then_press():
    world = ToyWorld()
    plans: list = []
    best, best_d, current, tried, _ = _search(world, objective, [SQUEEZE, OTHER, PRESS], tried_plans=plans)
    assert best == [] and best_d == current == 10.0 and tried == 3
    assert sorted(d for d, _ in plans) == [11.0, 11.0, 12.0]
    seq, d, n = lookahead(world, objective, plans, lambda parts: [PRESS, OTHER], beam=2)
    assert seq == [SQUEEZE, PRESS] and d == 8.0 and n > 0
    assert world.snapshot() == (10.0, False)  # the world is left as it was given


def test_the_lookahead_respects_the_steps_left():
    world = ToyWorld()
    plans = [(11.0, [SQUEEZE])]
    assert lookahead(world, objective, plans, lambda parts: [PRESS], beam=1, max_actions=1)[0] == []
    assert lookahead(world, objective, plans, lambda parts: [PRESS], beam=1, max_actions=2)[0] == [SQUEEZE, PRESS]


def test_seams_lie_between_neighbouring_cells_of_one_layer():
    from pipeline.runner.oracle import seam_centres
    from pipeline.world.base import cell_center

    cells = [(1, 1, 0), (2, 1, 0), (2, 2, 0), (1, 1, 1), (4, 4, 0)]
    seams = seam_centres(cells)
    mid = lambda a, b: 0.5 * (np.asarray(cell_center(a)) + np.asarray(cell_center(b)))  # noqa: E731
    want = [mid((1, 1, 0), (2, 1, 0)), mid((1, 1, 0), (2, 2, 0)), mid((2, 1, 0), (2, 2, 0))]
    assert len(seams) == 3
    for w in want:
        assert any(np.allclose(s, w) for s in seams)
    assert seam_centres([(0, 0, 0)]) == [] and seam_centres(None) == []
