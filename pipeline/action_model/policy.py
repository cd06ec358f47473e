"""Policies behind one small contract -- ``fit(state, goal, actions)`` and ``predict(state, goal) ->
(B, 5)`` normalised grasps -- and the grasp predictor the sculpting pipeline calls.

state, goal: a representation's model inputs (B, N, C) float32; actions (B, 5) float32 in [-1, 1].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.world.base import Grasp

from .representation import StackPairs, frame_anchors, from_frame, make_inputs


class DirectPolicy:
    """A trained ActionModel as a policy (the DM rows of Table 1)."""

    def __init__(self, model, representation: str):
        self.model, self.representation = model, representation

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "DirectPolicy":
        from .checkpoint import load_checkpoint

        model, blob = load_checkpoint(path)
        return cls(model, blob["representation"])

    def fit(self, state=None, goal=None, actions=None) -> "DirectPolicy":
        return self  # trained by pipeline.action_model.train

    def predict(self, state: np.ndarray, goal: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """(B, N, C) x 2 -> (B, 5) float32 normalised grasps."""
        import torch

        self.model.eval()
        out = []
        with torch.no_grad():
            for i in range(0, len(state), batch_size):
                out.append(self.model(torch.as_tensor(state[i:i + batch_size]),
                                      torch.as_tensor(goal[i:i + batch_size])).numpy())
        return np.concatenate(out) if out else np.zeros((0, 5), np.float32)


def checkpoint_primitive(path: str | Path) -> str:
    """The primitive an action checkpoint was trained for ('grasp' for checkpoints from before presses)."""
    from .checkpoint import read_checkpoint

    return str((read_checkpoint(path).get("config") or {}).get("primitive", "grasp"))


def checkpoint_goals(path: str | Path) -> str:
    """The goal form an action checkpoint was trained on (``ActionConfig.goals``; 'observed' for checkpoints from
    before relabeled goals)."""
    from .checkpoint import read_checkpoint

    return str((read_checkpoint(path).get("config") or {}).get("goals", "observed"))


class GraspPredictor:
    """From cluster stacks to a physical Grasp: what the trial runner calls for each sub-goal."""

    def __init__(self, policy, representation: str, n_points: int):
        self.policy, self.representation, self.n_points = policy, representation, n_points

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "GraspPredictor":
        """Load a trained action checkpoint (best.pt of `sculpt train actions`); a press model is refused."""
        from pipeline.common.errors import InputError

        if checkpoint_primitive(path) == "press":
            raise InputError("the checkpoint predicts presses, not grasps (give it as the press model)",
                             file=str(path), field="action_model")
        p = DirectPolicy.from_checkpoint(path)
        return cls(p, p.representation, p.model.cfg.n_points)

    def predict_normalized(self, clusters: np.ndarray, subgoals: np.ndarray, selected) -> np.ndarray:
        """clusters, subgoals: (B, K, P, 3) metres; selected: (B,) cluster indices -> (B, 5) normalised
        actions in the world frame."""
        pairs = StackPairs(clusters, subgoals, selected)
        state, goal = make_inputs(self.representation, pairs, self.n_points)
        return from_frame(self.policy.predict(state, goal), frame_anchors(self.representation, pairs))

    def predict_grasps(self, clusters: np.ndarray, subgoals: np.ndarray, selected) -> list[Grasp]:
        """clusters, subgoals: (B, K, P, 3) metres; selected: (B,) cluster indices -> B Grasps."""
        return [Grasp.from_normalized(a) for a in self.predict_normalized(clusters, subgoals, selected)]

    def predict_grasp(self, clusters: np.ndarray, subgoal: np.ndarray, cluster: int) -> Grasp:
        """clusters, subgoal: (K, P, 3) metres, the current clusters and the sub-goal; cluster: the
        modified cluster's index -> the Grasp (physical units, inside ACTION_BOUNDS)."""
        return self.predict_grasps(np.asarray(clusters)[None], np.asarray(subgoal)[None], [cluster])[0]


class PressPredictor:
    """From cluster stacks to a physical Press: a model trained on press tuples (its output in the 5D
    layout, d ignored), for the refinement's 'flatten' sub-goals."""

    def __init__(self, policy, representation: str, n_points: int):
        self.grasps = GraspPredictor(policy, representation, n_points)  # the same inputs; its output read as a press

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "PressPredictor":
        """Load a press checkpoint (``sculpt train actions --set primitive=press``); a grasp model is refused."""
        from pipeline.common.errors import InputError

        primitive = checkpoint_primitive(path)
        if primitive != "press":
            raise InputError(f"the checkpoint predicts {primitive}s, not presses (train one with "
                             "`sculpt train actions --set primitive=press`)", file=str(path), field="press_model")
        p = DirectPolicy.from_checkpoint(path)
        return cls(p, p.representation, p.model.cfg.n_points)

    def predict_press(self, clusters: np.ndarray, subgoal: np.ndarray, cluster: int):
        """clusters, subgoal: (K, P, 3) metres; cluster: the flattened cluster -> the Press (in PRESS_BOUNDS)."""
        from .evaluate import press_from_normalized

        pred = self.grasps.predict_normalized(np.asarray(clusters)[None], np.asarray(subgoal)[None], [cluster])
        return press_from_normalized(pred[0])[0]
