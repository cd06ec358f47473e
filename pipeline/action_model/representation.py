"""The three state representations of Table 1, turning (state, goal) cluster stacks into model inputs.

- ``cluster``: the selected cluster of the state and of the goal (next state / sub-goal), resampled
  to the model's n_points: inputs (T, n, 3) each.
- ``full``: the whole clay (all K clusters together) downsampled by farthest point sampling: (T, n, 3).
- ``flow``: the selected state cluster with its coherent-point-drift displacement toward the goal
  cluster as extra features: state input [xyz, flow] and goal input [xyz + flow, flow], (T, n, 6).
- ``context``: the whole clay before and after (as ``full``), expressed in the frame of the selected
  state cluster's centroid, and the grasp point predicted as an offset from that centroid: the model
  sees where to act (the frame's origin) and the clay around it. Not in the paper; it is the Cluster
  representation's focus with the Full representation's view (see reports/table1/README.md).

Representations in ``FRAMED`` express their actions in that frame too: ``frame_anchors`` gives each
item's anchor, ``to_frame`` / ``from_frame`` move normalised actions into and out of it, so a policy
trained on framed inputs predicts framed actions and every caller turns them back into world grasps.

A *pair source* is any object with ``selected_pairs() -> (state (T, P, 3), goal (T, P, 3))`` and
``full_pairs() -> iterator of (state (K*P, 3), goal (K*P, 3))``; the grasp dataset and the
pre-training set both are.
"""

from __future__ import annotations

from typing import Iterator, Protocol

import numpy as np

from pipeline.common.errors import InputError
from pipeline.geometry.sampling import farthest_point_sampling
from pipeline.world.base import normalize_positions

from .flow import flow_fields

REPRESENTATIONS = ("cluster", "full", "flow", "context")
FRAMED = ("context",)  # representations whose inputs and actions are relative to an anchor


class PairSource(Protocol):
    def selected_pairs(self) -> tuple[np.ndarray, np.ndarray]: ...
    def full_pairs(self) -> Iterator[tuple[np.ndarray, np.ndarray]]: ...
    def __len__(self) -> int: ...


def check_representation(name: str) -> str:
    """The representation name, or InputError listing the valid ones."""
    if name not in REPRESENTATIONS:
        raise InputError(f"unknown representation '{name}'. Available: {', '.join(REPRESENTATIONS)}",
                         field="representation")
    return name


def input_dim(representation: str) -> int:
    """Channels per point the model sees: 3 (xyz) or 6 (xyz + flow) for ``flow``."""
    return 6 if check_representation(representation) == "flow" else 3


def _subsample_idx(points: np.ndarray, n: int) -> np.ndarray:
    """(n,) indices: all points when P == n, else FPS (deterministic start), padded by repeats if P < n."""
    p = len(points)
    if p == n:
        return np.arange(n)
    if p > n:
        return farthest_point_sampling(points, n, start=0)
    return np.concatenate([np.arange(p), np.arange(n - p) % p])


def subsample(points: np.ndarray, n: int) -> np.ndarray:
    """(P, C) -> (n, C) float32 by farthest point sampling on the first three columns."""
    return np.asarray(points, np.float32)[_subsample_idx(np.asarray(points)[:, :3], n)]


def make_inputs(representation: str, source: PairSource, n_points: int,
                flow: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model inputs of every item of ``source``: state (T, n_points, C), goal (T, n_points, C) float32.

    ``flow`` (T, P, 3) may be passed in (a cache of ``compute_flow``) for the flow representation.
    """
    check_representation(representation)
    if representation in ("full", "context"):
        anchors = frame_anchors(representation, source)
        s_out, g_out = [], []
        for i, (s, g) in enumerate(source.full_pairs()):
            shift = anchors[i] if anchors is not None else np.zeros(3, np.float32)
            s_out.append(subsample(s, n_points) - shift)
            g_out.append(subsample(g, n_points) - shift)
        if not s_out:
            return np.zeros((0, n_points, 3), np.float32), np.zeros((0, n_points, 3), np.float32)
        return np.stack(s_out), np.stack(g_out)
    states, goals = source.selected_pairs()
    if representation == "cluster":
        return (np.stack([subsample(s, n_points) for s in states]) if len(states) else states.astype(np.float32),
                np.stack([subsample(g, n_points) for g in goals]) if len(goals) else goals.astype(np.float32))
    if flow is None:
        flow = compute_flow(states, goals)
    if flow.shape != states.shape:
        raise ValueError(f"flow must match the states (T, P, 3) {states.shape}, got {flow.shape}")
    s_out, g_out = [], []
    for s, f in zip(states, flow):
        idx = _subsample_idx(s, n_points)
        s, f = s[idx], f[idx]
        s_out.append(np.concatenate([s, f], 1))
        g_out.append(np.concatenate([s + f, f], 1))
    if not s_out:
        return np.zeros((0, n_points, 6), np.float32), np.zeros((0, n_points, 6), np.float32)
    return np.stack(s_out).astype(np.float32), np.stack(g_out).astype(np.float32)


def frame_anchors(representation: str, source: PairSource) -> np.ndarray | None:
    """(T, 3) float32 metres: each item's frame origin (the selected state cluster's centroid) for a
    representation in FRAMED; None for the others (world frame)."""
    if check_representation(representation) not in FRAMED:
        return None
    states, _ = source.selected_pairs()
    if len(states) == 0:
        return np.zeros((0, 3), np.float32)
    return np.asarray(states, np.float64).mean(axis=1).astype(np.float32)


def to_frame(actions: np.ndarray, anchors: np.ndarray | None) -> np.ndarray:
    """Normalised world actions (T, 5) -> the frame of ``anchors`` (T, 3) metres: x, y, z become the
    offset from the anchor in normalised units; rz and d are unchanged. None: unchanged."""
    actions = np.asarray(actions, np.float32)
    if anchors is None:
        return actions
    out = actions.copy()
    out[:, :3] -= normalize_positions(anchors)
    return out


def from_frame(actions: np.ndarray, anchors: np.ndarray | None) -> np.ndarray:
    """Inverse of ``to_frame``: framed actions (T, 5) -> normalised world actions, clipped to [-1, 1]."""
    actions = np.asarray(actions, np.float32)
    if anchors is None:
        return actions
    out = actions.copy()
    out[:, :3] = np.clip(out[:, :3] + normalize_positions(anchors), -1.0, 1.0)
    return out


def model_config_for(name_or_cfg, representation: str):
    """The ModelConfig a representation trains: a framed representation supplies its own frame, so a
    centred architecture's centring (on the whole clay's centroid) is turned off for it, and the model
    is told its grasp points are relative to that frame (``framed``)."""
    from dataclasses import replace

    from .model import ModelConfig, model_config

    cfg = name_or_cfg if isinstance(name_or_cfg, ModelConfig) else model_config(name_or_cfg)
    return replace(cfg, centre=False, framed=True) if check_representation(representation) in FRAMED else cfg


def compute_flow(states: np.ndarray, goals: np.ndarray, max_iter: int = 50) -> np.ndarray:
    """Non-rigid CPD displacement of every state point toward its goal cloud: (T, P, 3) float32."""
    return flow_fields(states, goals, method="nonrigid", max_iter=max_iter)


class StackPairs:
    """A pair source over cluster stacks: state (T, K, P, 3), goal (T, K, P, 3), selected (T,) int."""

    def __init__(self, state: np.ndarray, goal: np.ndarray, selected):
        self.state = np.asarray(state, np.float32)
        self.goal = np.asarray(goal, np.float32)
        self.selected = np.asarray(selected, np.int64).reshape(-1)
        if self.state.ndim != 4 or self.state.shape != self.goal.shape or len(self.selected) != len(self.state):
            raise ValueError(f"expected state and goal (T, K, P, 3) and selected (T,), got {self.state.shape}, "
                             f"{self.goal.shape}, {self.selected.shape}")

    def __len__(self) -> int:
        return len(self.state)

    def selected_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        i = np.arange(len(self))
        return self.state[i, self.selected], self.goal[i, self.selected]

    def full_pairs(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for s, g in zip(self.state, self.goal):
            yield s.reshape(-1, 3), g.reshape(-1, 3)
