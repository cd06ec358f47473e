"""Press tuples relabeled as the sub-goals a reasoner asks (hindsight relabeling).

A collected press's goal is the clay it made: lowered and spread. The refinement's reasoner asks for a
'flatten' of one cluster in the paper's form (``pipeline.geometry.modify.flatten``: the cluster's heights
scaled toward its lowest point, x and y kept, the other clusters as they are), which no press makes
exactly. A press model trained on the made goals meets goals of another kind in the pipeline. Here each
press tuple's goal is replaced by the paper's flatten of the selected cluster at the weight that lowers
its top as far as the press lowered the region's (``flatten_weight``): the model learns which press makes
a requested lowering, from goals of the form it will be given.

    sculpt train actions --data runs/grasps-mixc-ci --set primitive=press --set goals=flatten ...
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.geometry.modify import SHRINK, flatten
from pipeline.subgoal.search import top_height

GOALS = ("observed", "flatten")


def flatten_weight(before: np.ndarray, after: np.ndarray) -> float:
    """The paper's flatten weight (in [0, 1]) whose sub-goal brings the top of ``before`` (P, 3) m, its
    ``top_height`` above its lowest point, down as far as the top of ``after`` (the same region after
    the press) came: h' / h = 1 - SHRINK * w. A region that did not come down asks 0; one that came down
    by more than weight 1's half asks 1."""
    b = np.asarray(before, np.float64)
    floor = float(b[:, 2].min())
    h0 = top_height(b) - floor
    if h0 <= 0:
        return 0.0
    h1 = top_height(after) - floor
    return float(np.clip((1.0 - h1 / h0) / SHRINK, 0.0, 1.0))


def press_flatten_weights(ds) -> np.ndarray:
    """(T,) ``flatten_weight`` of each press tuple's selected cluster before and its region after; NaN for
    the grasp tuples."""
    before, after = ds.selected_pairs()
    weights = np.full(len(ds), np.nan)
    for i in np.flatnonzero(np.asarray(ds.kind) == "press"):
        weights[i] = flatten_weight(before[i], after[i])
    return weights


def as_flatten_subgoals(ds):
    """A GraspDataset whose press tuples' goals are the state's clusters with the selected one flattened at
    ``press_flatten_weights`` (the selected cluster before and its region after); grasp tuples are kept as
    collected."""
    weights = press_flatten_weights(ds)
    nxt = np.array(ds.next_clusters, copy=True)
    next_selected = np.array(ds.next_selected, copy=True)
    for i in np.flatnonzero(np.isfinite(weights)):
        k = int(ds.selected[i])
        nxt[i] = ds.state_clusters[i]
        nxt[i, k] = flatten(ds.state_clusters[i, k], float(weights[i]))
        next_selected[i] = k
    return replace(ds, next_clusters=nxt, next_selected=next_selected)
