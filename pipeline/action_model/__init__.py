"""The point-cloud action model (paper: Point Cloud Action Model; Table 1).

- ``model``: siamese PointNet (N x 1088 per branch at full size) + cross-attention + projection + heads;
  architectures are JSON files in ``configs/`` (``list_models``, ``create_model``).
- ``pretrain_data``: synthetic (state, next state) pairs from the modification API, CD/EMD labels.
- ``grasp_data``: the clay-world grasp dataset (collection, shards, shape-held-out splits).
- ``representation``: cluster / full / flow / context inputs; ``flow``: coherent point drift.
- ``train``: pre-training and DM frozen / unfrozen / end-to-end; ``baselines``: VINN, NN-greedy, Random.
- ``evaluate``: MSE and the synthetic-goal experiment; ``table1``: the whole table.
- ``policy.GraspPredictor``: what the sculpting pipeline calls (clusters + sub-goal -> Grasp).

Importing this package loads torch (the model); the `sculpt` CLI imports it only inside its handlers.
"""

from .model import ModelConfig, create_model, list_models, model_config
from .policy import DirectPolicy, GraspPredictor
from .representation import REPRESENTATIONS

__all__ = ["ModelConfig", "create_model", "list_models", "model_config", "DirectPolicy", "GraspPredictor",
           "REPRESENTATIONS"]
