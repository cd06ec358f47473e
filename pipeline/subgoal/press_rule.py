"""The geometric rule that turns a 'flatten' sub-goal into a press (the pipeline's press, no learning).

For cluster c of the ordered clusters (K, P, 3) and its sub-goal (the flattened cluster):
- (x, y): the sub-goal cluster's centroid (flatten keeps x and y); where the whole perceived clay is
  given, moved across the pad onto the middle of the clay's run there (the run of clay along the
  pad's closing axis through the centroid), or at least half a cell inside its ends: a cluster can
  be one flank of a ball or a bar, and a pad centred on a flank pushes the clay sideways, off the
  bar, and makes it wider rather than lower (at `ci`, seed 0, a line pressed 2-5 mm off its axis
  ended 0.4% farther from its goal; centred, 4.4% closer);
- z: the sub-goal cluster's top, its TOP_QUANTILE height (perceived points are noisy; the maximum
  would follow one outlier), at least the press's 3 mm floor;
- rz: the pads' closing axis across the cluster's longest horizontal extent (its principal axis), so
  that the pad, narrow along its closing axis and a plate wide across it, lies along the part it
  presses (a bar is pressed along its length, not across it).
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.world.base import PRESS_BOUNDS, Press, wrap_rz

TOP_QUANTILE = 0.95
CENTRE_BAND = 0.003  # m: clay this close to the line through the centroid is the run the pad is centred on
CENTRE_GAP = 0.003  # m: a gap this wide ends the run


def principal_axis(points: np.ndarray) -> np.ndarray:
    """The unit x-y direction of a cloud's (P, 3) largest horizontal spread."""
    q = np.asarray(points, np.float64)[:, :2]
    q = q - q.mean(0)
    w, v = np.linalg.eigh(q.T @ q)
    return v[:, int(np.argmax(w))]


def centred_on_run(clay: np.ndarray, centre: np.ndarray, rz: float) -> np.ndarray:
    """``centre`` (2,) moved along the horizontal axis (cos rz, sin rz) onto the middle of the run of ``clay``
    (M, 3) m through it, or at least half a cell inside the run's ends where the run is wider than a
    cell; unchanged where no clay lies on that line."""
    from pipeline.geometry.runs import axis_run
    from pipeline.world.base import CELL_SIZE

    run = axis_run(clay, (float(centre[0]), float(centre[1]), 0.0), rz, across=CENTRE_BAND, height=np.inf,
                   gap=CENTRE_GAP)
    if run is None:
        return np.asarray(centre, np.float64)
    lo, hi = run
    inset = min(0.5 * CELL_SIZE, 0.5 * (hi - lo))
    t = float(np.clip(0.0, lo + inset, hi - inset))
    return np.asarray(centre, np.float64) + t * np.array([math.cos(rz), math.sin(rz)])


def press_for_flatten(clusters: np.ndarray, goal_clusters: np.ndarray, cluster: int,
                      clay: np.ndarray | None = None) -> Press:
    """The press that brings cluster ``cluster`` of ``clusters`` (K, P, 3) m down to its sub-goal
    ``goal_clusters[cluster]`` (the rule in the module docstring); ``clay`` (M, 3) m: all the perceived clay,
    to centre the pad on."""
    goal = np.asarray(goal_clusters[cluster], dtype=np.float64)
    centre = goal[:, :2].mean(0)
    z = float(np.clip(np.quantile(goal[:, 2], TOP_QUANTILE), *PRESS_BOUNDS["z"]))
    axis = principal_axis(np.asarray(clusters[cluster], dtype=np.float64))
    rz = wrap_rz(math.atan2(float(axis[1]), float(axis[0])) + math.pi / 2)
    if clay is not None and len(clay):
        centre = centred_on_run(np.asarray(clay, np.float64), centre, rz)
    x = float(np.clip(centre[0], *PRESS_BOUNDS["x"]))
    y = float(np.clip(centre[1], *PRESS_BOUNDS["y"]))
    return Press(x, y, z, rz)


def press_after_squeeze(grasp, goal: np.ndarray) -> Press:
    """The press that completes a squeeze toward a volume-kept sub-goal ``goal`` (P, 3) m: a squeeze makes clay
    narrower and taller, the sub-goal is narrower and no taller, so the squeezed clay is pressed down to the
    sub-goal's top (TOP_QUANTILE) at the grasp's (x, y) with the pads' closing axis across the grasp's (along
    the direction the squeezed clay grew), which sends it further along (the oracle's follow-up press)."""
    z = float(np.clip(np.quantile(np.asarray(goal, np.float64)[:, 2], TOP_QUANTILE), *PRESS_BOUNDS["z"]))
    x = float(np.clip(grasp.x, *PRESS_BOUNDS["x"]))
    y = float(np.clip(grasp.y, *PRESS_BOUNDS["y"]))
    return Press(x, y, z, wrap_rz(grasp.rz + math.pi / 2))
