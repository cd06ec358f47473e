"""The direct action model: a siamese PointNet embedding of (state, sub-goal), cross-attention,
a projection to a small latent, and two heads on that latent -- the pre-training distance head
(gamma*CD + (1-gamma)*EMD between state and next state) and the action MLP (5D grasp in [-1, 1]).

Two options of the action head, off in the paper's architectures (``geometry.py`` computes both from
the input clouds; no learned part): ``width_profile`` feeds the head the state's and the sub-goal's
horizontal extents along that many directions and their heights beside the latent, so a head on a
frozen, direction-blind embedding can still see where the clay narrows; ``d_relative`` makes the head
predict the fingertip distance as a fraction of the clay the plates sweep along the predicted closing
axis, so a predicted grasp always closes on the clay it is aimed at.

Architectures are JSON files in ``configs/`` (adding a model is adding a file); ``list_models()``
shows them, ``create_model(name, in_dim)`` builds one. ``shared_weights`` (default true: a siamese
network in the strict sense) makes the state and sub-goal branches one PointNet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from pipeline.common.config import from_dict, load_json_config, to_dict
from pipeline.common.errors import InputError

from .geometry import profile_dim, profile_features, relative_fingertip_distance
from .pointnet import PointNetEncoder, feature_transform_regularizer

CONFIG_DIR = Path(__file__).parent / "configs"


@dataclass
class ModelConfig:
    """Architecture of the direct action model (one JSON file per named architecture)."""

    n_points: int = 256  # points per cloud the model sees (clouds are resampled to this)
    local_dim: int = 64  # width of the per-point features after the feature transform (paper: 64)
    global_dim: int = 1024  # max-pooled global feature (paper: 1024); embedding width local+global
    input_transform: bool = True  # PointNet's 3x3 input T-Net
    feature_transform: bool = True  # PointNet's feature T-Net (local_dim x local_dim)
    shared_weights: bool = True  # one PointNet for both branches (siamese); false: two PointNets
    attn_dim: int = 128  # width the cross-attention runs at; equal to local+global: no pre-projection
    attn_heads: int = 4  # heads of the cross-attention
    latent_dim: int = 64  # the small latent both heads read
    proj_hidden: int = 256  # hidden width of the projection to the latent
    action_hidden: tuple[int, ...] = (256, 256)  # hidden widths of the action MLP
    distance_hidden: int = 128  # hidden width of the pre-training distance head
    coord_scale: float = 20.0  # metres -> model units (1 / 0.05 m), applied to every input feature
    dropout: float = 0.0  # dropout in the action MLP
    ft_reg: float = 0.001  # weight of PointNet's feature-transform orthogonality penalty
    # Translation-equivariant variant: both clouds are expressed in the frame of the state cloud's centroid
    # (so the network sees the shape and its change, not where the clay lies on the table) and the grasp
    # point is predicted as an offset from that centroid, at most offset_range (normalised units) away.
    centre: bool = False
    offset_range: float = 1.0  # 1.0: anywhere in the action box (the full clay can be 12 cm wide)
    # The action head's geometric inputs and outputs (geometry.py; 0 / false: the paper's head).
    width_profile: int = 0  # directions of the extent profiles the head reads beside the latent
    d_relative: bool = False  # d = a predicted fraction of the swept clay's extent along the closing axis
    d_fraction_range: tuple[float, float] = (0.3, 1.3)  # the fraction's range (sigmoid-scaled)
    # rz from a (cos 2rz, sin 2rz) pair the head predicts (a closing axis is the same under a half turn;
    # the profile's second harmonic is linear in the extents, the angle is not)
    rz_double_angle: bool = False
    # whether the inputs and the predicted x, y, z are relative to an anchor (a framed representation:
    # representation.FRAMED); set by representation.model_config_for, read by d_relative
    framed: bool = False


def list_models() -> list[str]:
    """Names of the architectures in ``configs/`` (file stems)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.json"))


def model_config(name: str) -> ModelConfig:
    """The ModelConfig of a named architecture, or of a JSON file path."""
    path = Path(name)
    if path.suffix == ".json" and path.exists():
        return load_json_config(ModelConfig, path)
    if name not in list_models():
        raise InputError(f"unknown action model architecture '{name}'. Available: {', '.join(list_models())}")
    return load_json_config(ModelConfig, CONFIG_DIR / f"{name}.json")


class CrossAttention(nn.Module):
    """Each branch attends to the other (one shared attention layer), with residual + LayerNorm."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise InputError(f"attn_dim {dim} is not divisible by attn_heads {heads}", field="attn_heads")
        self.attn = nn.MultiheadAttention(dim, heads, batch_first=True)
        self.norm = nn.LayerNorm(dim)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """a: (B, N, D), b: (B, M, D) -> a attended by b (B, N, D), b attended by a (B, M, D)."""
        a2, _ = self.attn(a, b, b, need_weights=False)
        b2, _ = self.attn(b, a, a, need_weights=False)
        return self.norm(a + a2), self.norm(b + b2)


class SiameseEmbedding(nn.Module):
    """(state, goal) clouds -> latent (B, L): PointNet per branch (N x local+global), cross-attention,
    max-pool, projection."""

    def __init__(self, cfg: ModelConfig, in_dim: int = 3):
        super().__init__()
        self.cfg, self.in_dim = cfg, in_dim
        make = lambda: PointNetEncoder(in_dim, cfg.local_dim, cfg.global_dim,  # noqa: E731
                                       cfg.input_transform, cfg.feature_transform)
        self.state_net = make()
        self.goal_net = self.state_net if cfg.shared_weights else make()
        emb = self.state_net.out_dim
        self.pre = nn.Identity() if cfg.attn_dim == emb else nn.Linear(emb, cfg.attn_dim)
        self.cross = CrossAttention(cfg.attn_dim, cfg.attn_heads)
        self.project = nn.Sequential(nn.Linear(2 * cfg.attn_dim, cfg.proj_hidden), nn.ReLU(),
                                     nn.Linear(cfg.proj_hidden, cfg.latent_dim))

    def point_features(self, state: torch.Tensor, goal: torch.Tensor):
        """state, goal: (B, N, C) metres -> per-point embeddings (B, N, local+global) each, and the
        feature-transform penalty (scalar)."""
        s = self.cfg.coord_scale
        if self.cfg.centre:
            state, goal = centre_on_state(state, goal)
        fs, ts = self.state_net(state * s)
        fg, tg = self.goal_net(goal * s)
        reg = feature_transform_regularizer(ts) + feature_transform_regularizer(tg)
        return fs, fg, reg

    def forward(self, state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """state, goal: (B, N, C) float32 metres -> latent (B, L) float32, penalty (scalar)."""
        if state.shape[0] != goal.shape[0] or state.shape[2] != goal.shape[2]:
            raise ValueError(f"state (B, N, C) and goal (B, M, C) must agree, got {tuple(state.shape)}, {tuple(goal.shape)}")
        fs, fg, reg = self.point_features(state, goal)
        hs, hg = self.cross(self.pre(fs), self.pre(fg))
        pooled = torch.cat([hs.max(dim=1).values, hg.max(dim=1).values], dim=1)  # (B, 2 * attn_dim)
        return self.project(pooled), reg


def centre_on_state(state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Subtract the state cloud's xyz centroid from the xyz channels of both clouds (B, N, C); further
    channels (flow displacements) are vectors and stay as they are."""
    c = state[..., :3].mean(dim=1, keepdim=True)
    shift = lambda x: torch.cat([x[..., :3] - c, x[..., 3:]], dim=-1)  # noqa: E731
    return shift(state), shift(goal)


def normalized_centroid(state: torch.Tensor) -> torch.Tensor:
    """(B, N, C) metres -> the xyz centroid in normalised action units (B, 3), by ACTION_BOUNDS."""
    from pipeline.world.base import action_bounds_arrays

    lo, hi = (torch.as_tensor(b[:3], dtype=state.dtype, device=state.device) for b in action_bounds_arrays())
    return 2.0 * (state[..., :3].mean(dim=1) - lo) / (hi - lo) - 1.0


def _mlp(sizes: list[int], dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
            if dropout:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class ActionModel(nn.Module):
    """Embedding + distance head (pre-training) + action MLP (tanh, normalised 5D grasp)."""

    def __init__(self, cfg: ModelConfig, in_dim: int = 3):
        super().__init__()
        self.cfg, self.in_dim = cfg, in_dim
        self.embedding = SiameseEmbedding(cfg, in_dim)
        self.distance_head = _mlp([cfg.latent_dim, cfg.distance_hidden, 1])
        extra = profile_dim(cfg.width_profile)
        self.action_head = _mlp([cfg.latent_dim + extra, *cfg.action_hidden, 6 if cfg.rz_double_angle else 5],
                                cfg.dropout)
        self._frozen = False

    # --- freezing -----------------------------------------------------------------------------
    def freeze_embedding(self, frozen: bool = True) -> None:
        """Freeze (or unfreeze) the embedding: no gradients, and BatchNorm statistics kept (eval mode)."""
        self._frozen = frozen
        for p in self.embedding.parameters():
            p.requires_grad_(not frozen)
        self.train(self.training)

    @property
    def embedding_frozen(self) -> bool:
        return self._frozen

    def train(self, mode: bool = True) -> "ActionModel":
        super().train(mode)
        if self._frozen:
            self.embedding.eval()
        return self

    # --- heads --------------------------------------------------------------------------------
    def embed(self, state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, C), (B, N, C) -> latent (B, L), feature-transform penalty."""
        if self._frozen:
            with torch.no_grad():
                return self.embedding(state, goal)
        return self.embedding(state, goal)

    def predict_distance(self, state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-training head: (B, N, C) x 2 -> predicted weighted distance (B,) in label units, penalty."""
        z, reg = self.embed(state, goal)
        return self.distance_head(z).squeeze(1), reg

    def anchor(self, state: torch.Tensor) -> torch.Tensor | None:
        """What the action head's xyz is relative to: the state centroid (B, 3), normalised, when
        cfg.centre; else None (absolute)."""
        return normalized_centroid(state) if self.cfg.centre else None

    @property
    def reads_clouds(self) -> bool:
        """Whether the action head needs the input clouds besides the latent (its geometric options)."""
        return bool(self.cfg.width_profile or self.cfg.d_relative)

    def action_from_latent(self, z: torch.Tensor, anchor: torch.Tensor | None = None,
                           state: torch.Tensor | None = None, goal: torch.Tensor | None = None) -> torch.Tensor:
        """Latent (B, L) [and anchor (B, 3)] -> normalised grasp (B, 5) in [-1, 1]. A head with geometric
        options (``reads_clouds``) also needs the state and goal clouds (B, N, C) in metres."""
        if self.reads_clouds and (state is None or goal is None):
            raise ValueError("this action head reads the input clouds (width_profile / d_relative): pass them")
        if self.cfg.width_profile:
            z = torch.cat([z, profile_features(state, goal, self.cfg.width_profile, self.cfg.coord_scale)], dim=1)
        out = self.action_head(z)
        if not self.cfg.centre:
            xyz = torch.tanh(out[:, :3])
        else:
            if anchor is None:
                raise ValueError("a centred model needs the anchor (normalised state centroid) of each item")
            xyz = torch.clamp(anchor + self.cfg.offset_range * torch.tanh(out[:, :3]), -1.0, 1.0)
        if self.cfg.rz_double_angle:  # atan2 of the pair is 2 rz; rz / (pi / 2) is the normalised rz
            rz, raw_d = (torch.atan2(out[:, 4], out[:, 3]) / math.pi)[:, None], out[:, 5:6]
        else:
            rz, raw_d = torch.tanh(out[:, 3:4]), out[:, 4:5]
        if not self.cfg.d_relative:
            return torch.cat([xyz, rz, torch.tanh(raw_d)], dim=1)
        d = relative_fingertip_distance(raw_d[:, 0], xyz, rz[:, 0], state, self.cfg.d_fraction_range, self.cfg.framed)
        return torch.cat([xyz, rz, d[:, None]], dim=1)

    def predict_action(self, state: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, C) x 2 -> normalised grasp (B, 5) in [-1, 1] (x, y, z, rz, d), penalty."""
        z, reg = self.embed(state, goal)
        return self.action_from_latent(z, self.anchor(state), state, goal), reg

    def forward(self, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """(B, N, C) state and sub-goal clouds, metres -> (B, 5) normalised grasps."""
        return self.predict_action(state, goal)[0]


def create_model(name_or_cfg: str | ModelConfig | dict, in_dim: int = 3) -> ActionModel:
    """Build an ActionModel from an architecture name (configs/NAME.json), a ModelConfig or a dict."""
    if isinstance(name_or_cfg, str):
        cfg = model_config(name_or_cfg)
    elif isinstance(name_or_cfg, dict):
        cfg = from_dict(ModelConfig, name_or_cfg, source="model config")
    else:
        cfg = name_or_cfg
    return ActionModel(cfg, in_dim)


def config_dict(cfg: ModelConfig) -> dict:
    """Plain JSON form of a ModelConfig (for checkpoints and run folders)."""
    return to_dict(cfg)
