"""Which CLIP network, which weights, and from where (STYLE.md: the two vary independently).

An architecture is an open_clip model name (``open_clip.list_models()``) or a JSON file in
``evaluation/model_configs/`` (adding a model is adding a file; ``clay-tiny`` is a very small one for
tests). Weights are an open_clip pretrained tag (``'openai'``), an explicit checkpoint file, or
``'random'`` (seeded random weights: tests and speed benchmarks, never real scores).

Availability is decided *before* anything is loaded and without the network: a tag's weights are
used only when they are already in the Hugging Face or open_clip cache (or ``download=True`` asks
open_clip to fetch them on a connected machine). So scoring never hangs on a missing network.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from pipeline.common.errors import InputError
from pipeline.common.registry import Registry

RANDOM = "random"
MODEL_CONFIG_DIR = Path(__file__).with_name("model_configs")


@dataclass
class ClipConfig:
    """The CLIP model scores are computed with."""

    model: str = "ViT-B-32"  # architecture: open_clip name or evaluation/model_configs/<name>.json
    pretrained: str = "openai"  # open_clip weight tag, or 'random' (seeded random weights; tests, benchmarks)
    checkpoint: str | None = None  # explicit weights file (offline machines); the tag still gives preprocessing
    cache_dir: str | None = None  # open_clip / Hugging Face cache folder (None: their defaults)
    download: bool = False  # let open_clip download weights that are not cached (connected machines only)
    device: str = "cpu"  # 'cpu' or 'cuda[:N]'
    batch_size: int = 32  # images per forward pass
    seed: int = 0  # torch seed used to draw random weights
    threads: int | None = None  # torch CPU threads for this process (None: torch's default); 1 is fastest on a busy CPU


# Named model presets: tests and benchmarks build from these (STYLE.md: a CLIP model registry).
CLIP_PRESETS: Registry[ClipConfig] = Registry("CLIP model preset")


@CLIP_PRESETS.register("vit-b-32-openai")
def _vit_b_32_openai(**kw) -> ClipConfig:
    """The paper's CLIP: ViT-B-32 with OpenAI's weights (from the cache or a checkpoint)."""
    return ClipConfig(model="ViT-B-32", pretrained="openai", **kw)


@CLIP_PRESETS.register("vit-b-32-random")
def _vit_b_32_random(**kw) -> ClipConfig:
    """ViT-B-32's architecture with random weights: its speed equals the real model's."""
    return ClipConfig(model="ViT-B-32", pretrained=RANDOM, **kw)


@CLIP_PRESETS.register("tiny-random")
def _tiny_random(**kw) -> ClipConfig:
    """A very small CLIP (evaluation/model_configs/clay-tiny.json) with random weights, for tests."""
    return ClipConfig(model="clay-tiny", pretrained=RANDOM, **kw)


@dataclass
class WeightsStatus:
    """Where a model's weights come from, decided without loading or downloading them."""

    available: bool
    path: str | None  # file to load, or None for random weights / a download open_clip will do
    reason: str | None  # why they are unavailable (one line saying how to provide them)
    random: bool = False
    tag_cfg: dict = field(default_factory=dict)  # the tag's open_clip config (preprocessing, quick_gelu)


@dataclass
class ClipBundle:
    """A loaded CLIP: the model in eval mode, its image preprocessing and its tokenizer."""

    model: Any  # open_clip CLIP (torch.nn.Module)
    preprocess: Callable  # PIL image -> (3, S, S) float tensor, CLIP-normalised
    tokenizer: Callable  # list[str] -> (T, L) int tensor
    image_size: int  # S, the vision tower's input side in pixels
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    config: ClipConfig
    weights: WeightsStatus


def _open_clip():
    import open_clip

    if MODEL_CONFIG_DIR not in [Path(p) for p in open_clip.factory._MODEL_CONFIG_PATHS]:
        open_clip.add_model_config(MODEL_CONFIG_DIR)
    return open_clip


def check_config(cfg: ClipConfig) -> ClipConfig:
    """Validate names and values; unknown names fail with the valid choices."""
    oc = _open_clip()
    if cfg.model not in oc.list_models():
        raise InputError(f"unknown CLIP architecture. Available: {', '.join(oc.list_models())}",
                         field="clip.model", value=cfg.model)
    tags = oc.list_pretrained_tags_by_model(cfg.model)
    if cfg.pretrained != RANDOM and cfg.pretrained not in tags and cfg.checkpoint is None:
        raise InputError(f"unknown weight tag for {cfg.model}. Available: {', '.join(tags + [RANDOM])}, "
                         "or pass a checkpoint file", field="clip.pretrained", value=cfg.pretrained)
    if cfg.checkpoint is not None and not Path(cfg.checkpoint).is_file():
        raise InputError("checkpoint file not found", field="clip.checkpoint", value=cfg.checkpoint)
    if int(cfg.batch_size) < 1:
        raise InputError("batch size must be 1 or more", field="clip.batch_size", value=cfg.batch_size)
    if cfg.threads is not None and int(cfg.threads) < 1:
        raise InputError("threads must be 1 or more", field="clip.threads", value=cfg.threads)
    if not (cfg.device == "cpu" or cfg.device.startswith("cuda") or cfg.device == "mps"):
        raise InputError("device must be 'cpu', 'cuda', 'cuda:N' or 'mps'", field="clip.device", value=cfg.device)
    return cfg


def _how_to(cfg: ClipConfig) -> str:
    return (f"CLIP weights {cfg.model}/{cfg.pretrained} are not in the cache: pass --clip-checkpoint PATH, "
            "or run once on a connected machine with --clip-download to cache them")


def _cached_hf(repo_id: str, filename: str, cache_dir: str | None) -> str | None:
    try:
        from huggingface_hub import try_to_load_from_cache
    except ImportError:
        return None
    hit = try_to_load_from_cache(repo_id, filename, cache_dir=cache_dir)
    return hit if isinstance(hit, str) and os.path.isfile(hit) else None


def resolve_weights(cfg: ClipConfig) -> WeightsStatus:
    """Decide where the weights come from without touching the network.

    Order: an explicit checkpoint; 'random'; the tag's file in the Hugging Face cache (safetensors
    first) or open_clip's URL cache (~/.cache/clip); a download only when ``cfg.download``.
    """
    check_config(cfg)
    oc = _open_clip()
    tag_cfg = dict(oc.get_pretrained_cfg(cfg.model, cfg.pretrained) or {}) if cfg.pretrained != RANDOM else {}
    if cfg.checkpoint is not None:
        return WeightsStatus(True, str(Path(cfg.checkpoint).resolve()), None, tag_cfg=tag_cfg)
    if cfg.pretrained == RANDOM:
        return WeightsStatus(True, None, None, random=True)
    from open_clip.constants import HF_SAFE_WEIGHTS_NAME, HF_WEIGHTS_NAME

    hub = tag_cfg.get("hf_hub", "")
    if hub:
        repo_id, filename = os.path.split(hub)
        filename = filename or HF_WEIGHTS_NAME
        candidates = []
        if filename == HF_WEIGHTS_NAME:
            candidates.append(HF_SAFE_WEIGHTS_NAME)
        elif filename.endswith((".bin", ".pth")):
            candidates.append(filename[:-4] + ".safetensors")
        candidates.append(filename)
        for name in candidates:
            hit = _cached_hf(repo_id, name, cfg.cache_dir)
            if hit:
                return WeightsStatus(True, hit, None, tag_cfg=tag_cfg)
    url = tag_cfg.get("url", "")
    if url:
        target = Path(cfg.cache_dir or os.path.expanduser("~/.cache/clip")) / os.path.basename(url)
        if target.is_file():
            return WeightsStatus(True, str(target), None, tag_cfg=tag_cfg)
    if cfg.download and not _offline():
        return WeightsStatus(True, None, None, tag_cfg=tag_cfg)
    return WeightsStatus(False, None, _how_to(cfg), tag_cfg=tag_cfg)


def _offline() -> bool:
    return os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")


class WeightsUnavailable(RuntimeError):
    """The configured weights are not on this machine (the message says how to provide them)."""


def load_clip(cfg: ClipConfig, status: WeightsStatus | None = None) -> ClipBundle:
    """Load the model for ``cfg`` (weights per :func:`resolve_weights`); raises WeightsUnavailable."""
    import torch

    status = status or resolve_weights(cfg)
    if not status.available:
        raise WeightsUnavailable(status.reason)
    if cfg.threads is not None:
        torch.set_num_threads(int(cfg.threads))  # process-wide, as asked for
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("CUDA is not available to torch on this machine", field="clip.device", value=cfg.device)
    oc = _open_clip()
    kwargs: dict[str, Any] = {"device": cfg.device, "cache_dir": cfg.cache_dir}
    tag = status.tag_cfg
    if status.path is not None:
        pretrained = status.path
        # A file carries no preprocessing settings: take them from the tag, as open_clip would.
        kwargs.update(force_quick_gelu=bool(tag.get("quick_gelu", False)), image_mean=tag.get("mean"),
                      image_std=tag.get("std"), image_interpolation=tag.get("interpolation"),
                      image_resize_mode=tag.get("resize_mode"))
        os.environ.setdefault("HF_HUB_OFFLINE", "1")  # everything needed is local: never reach out
    elif status.random:
        pretrained = None
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        torch.manual_seed(int(cfg.seed))
    else:
        pretrained = cfg.pretrained  # cfg.download: open_clip fetches and caches it
    kwargs = {k: v for k, v in kwargs.items() if v is not None}
    import logging

    factory_log = logging.getLogger("open_clip.factory")
    level = factory_log.level
    if status.random:  # random weights are asked for: open_clip's "initialized randomly" warning is noise
        factory_log.setLevel(logging.ERROR)
    try:
        model, _, preprocess = oc.create_model_and_transforms(cfg.model, pretrained=pretrained, **kwargs)
    except RuntimeError as e:
        if "CUDA" in str(e) or "cuda" in str(e):
            raise InputError(f"cannot use device: {e}", field="clip.device", value=cfg.device) from e
        raise
    finally:
        factory_log.setLevel(level)
    model.eval()
    tokenizer = oc.get_tokenizer(cfg.model)
    size = model.visual.image_size
    size = int(size[0] if isinstance(size, (tuple, list)) else size)
    pp = getattr(model.visual, "preprocess_cfg", {}) or {}
    mean = tuple(pp.get("mean") or tag.get("mean") or oc.OPENAI_DATASET_MEAN)
    std = tuple(pp.get("std") or tag.get("std") or oc.OPENAI_DATASET_STD)
    return ClipBundle(model, preprocess, tokenizer, size, mean, std, cfg, status)


def preset(name: str, **overrides) -> ClipConfig:
    """A ClipConfig from a named preset, with field overrides."""
    return replace(CLIP_PRESETS.create(name), **overrides)
