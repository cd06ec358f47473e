"""The geometric rule that turns a 'flatten' sub-goal into a press (the pipeline's press, no learning).

For cluster c of the ordered clusters (K, P, 3) and its sub-goal (the flattened cluster):
- (x, y): the sub-goal cluster's centroid (flatten keeps x and y);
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


def principal_axis(points: np.ndarray) -> np.ndarray:
    """The unit x-y direction of a cloud's (P, 3) largest horizontal spread."""
    q = np.asarray(points, np.float64)[:, :2]
    q = q - q.mean(0)
    w, v = np.linalg.eigh(q.T @ q)
    return v[:, int(np.argmax(w))]


def press_for_flatten(clusters: np.ndarray, goal_clusters: np.ndarray, cluster: int) -> Press:
    """The press that brings cluster ``cluster`` of ``clusters`` (K, P, 3) m down to its sub-goal
    ``goal_clusters[cluster]`` (the rule in the module docstring)."""
    goal = np.asarray(goal_clusters[cluster], dtype=np.float64)
    centre = goal[:, :2].mean(0)
    z = float(np.clip(np.quantile(goal[:, 2], TOP_QUANTILE), *PRESS_BOUNDS["z"]))
    axis = principal_axis(np.asarray(clusters[cluster], dtype=np.float64))
    rz = wrap_rz(math.atan2(float(axis[1]), float(axis[0])) + math.pi / 2)
    x = float(np.clip(centre[0], *PRESS_BOUNDS["x"]))
    y = float(np.clip(centre[1], *PRESS_BOUNDS["y"]))
    return Press(x, y, z, rz)
