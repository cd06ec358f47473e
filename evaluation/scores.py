"""Score trial directories and write each trial's scores.json (the schema analysis reads).

``TrialScorer`` holds the settings and the models (loaded once, shared by many trials) and runs every
score of the registry (evaluation.registry: CLIP, PointCLIP-v2, the LLM rating, geometry, each in its
own module); ``score_trials`` is the resumable loop behind ``sculpt score``. A score
that cannot be computed here (no CLIP weights, no LLM module, no goal) is recorded with its reason and
the others are still written. The trial directory is only ever given its scores.json, atomically.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Sequence


from pipeline.common.config import to_dict
from pipeline.common.errors import InputError
from pipeline.common.io import dumps, write_json
from pipeline.trial import TrialReader
from pipeline.trial import layout

# each score module registers its score; the order here is the order they run and appear in scores.json
from . import score_clip  # noqa: F401, I001
from . import score_pointclip  # noqa: F401
from . import score_llm  # noqa: F401
from . import score_geometry  # noqa: F401
from . import templates as T
from .clay import ClayConfig, check_clay_config, final_clay, step_clay
from .clip_models import ClipConfig, WeightsStatus, check_config, load_clip, resolve_weights
from .fits import trial_fits
from .geometry_scores import GeometryConfig
from .llm_rating import LLMRatingConfig, make_rating_backend
from .metrics import METRICS
from .pointclip import PointClipConfig, check_projection, view_weights
from .registry import SCORES, Frame, TrialView

SCHEMA_VERSION = 1
# Settings that change how fast, not what: left out of the digest that decides whether to re-score.
_NOT_IN_DIGEST = {("clip", "device"), ("clip", "batch_size"), ("clip", "download"), ("clip", "cache_dir"),
                  ("clip", "threads")}


@dataclass
class ScoreConfig:
    """Every setting of `sculpt score` (written into scores.json's 'config')."""

    clip: ClipConfig = field(default_factory=ClipConfig)
    camera: str = "iso"  # which rendered view CLIP scores (view_<camera>_<px>.png)
    image_px: int = 224  # preferred image size; else the next larger one present, else the largest
    clip_templates: tuple[str, ...] = T.CLIP_TEMPLATES
    clip_default: str = T.CLIP_DEFAULT  # the template of summary.clip
    pointclip_enabled: bool = True
    pointclip: PointClipConfig = field(default_factory=PointClipConfig)
    pointclip_templates: tuple[str, ...] = T.POINTCLIP_TEMPLATES
    pointclip_default: str = T.POINTCLIP_DEFAULT  # the template of summary.pointclip
    pointclip_batch_clouds: int = 8  # clouds projected and encoded together
    llm: LLMRatingConfig = field(default_factory=LLMRatingConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    clay: ClayConfig = field(default_factory=ClayConfig)  # which points are the clay (evaluation.clay)
    # settings of the scores that declare their own (Score.options): {score name: its settings}
    options: dict = field(default_factory=lambda: default_options())


def default_options() -> dict:
    """{score name: its settings' defaults} of every registered score that declares settings."""
    return {score.name: to_dict(score.options()) for score in SCORES if score.options is not None}


def score_options(score_name: str, raw: dict | None):
    """The settings dataclass of ``score_name`` from ``raw`` (a ScoreConfig.options entry; None: defaults)."""
    from pipeline.common.config import from_dict

    score = SCORES.get(score_name)
    if score.options is None:
        raise InputError(f"score {score_name!r} takes no options", field=f"options.{score_name}")
    opts = from_dict(score.options, dict(raw or {}), source=f"options.{score_name}")
    if hasattr(opts, "check"):
        opts.check()
    return opts


def check_score_config(cfg: ScoreConfig) -> ScoreConfig:
    """Validate every field; returns cfg with templates de-duplicated and defaults included."""
    check_config(cfg.clip)
    check_clay_config(cfg.clay)
    try:
        layout.image_name(cfg.camera, cfg.image_px)
    except ValueError:
        raise InputError("camera names are lower-case letters and digits", field="camera", value=cfg.camera) from None
    if int(cfg.image_px) < 1:
        raise InputError("must be 1 or more", field="image_px", value=cfg.image_px)
    clip_t = T.check_templates(cfg.clip_templates, cfg.clip_default, field="clip_templates")
    pc_t = T.check_templates(cfg.pointclip_templates, cfg.pointclip_default, field="pointclip_templates")
    check_projection(cfg.pointclip.projection)
    view_weights(cfg.pointclip)
    if int(cfg.pointclip_batch_clouds) < 1:
        raise InputError("must be 1 or more", field="pointclip_batch_clouds", value=cfg.pointclip_batch_clouds)
    if not isinstance(cfg.options, dict):
        raise InputError("options must be an object {score name: settings}", field="options", value=cfg.options)
    options = {**{k: None for k in default_options()}, **cfg.options}  # every declared section, defaults filled
    options = {name: to_dict(score_options(name, raw)) for name, raw in options.items()}
    return dataclasses.replace(cfg, clip_templates=tuple(clip_t), pointclip_templates=tuple(pc_t), options=options)


def config_digest(cfg: ScoreConfig) -> str:
    """sha256 of the settings that change the scores (not device, batch size, threads or cache folder)."""
    data = to_dict(cfg)
    if not data.get("options"):  # no score declares settings: the digest of the configs before options existed
        data.pop("options", None)
    for section, key in _NOT_IN_DIGEST:
        data.get(section, {}).pop(key, None)
    return hashlib.sha256(dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def _versions() -> dict:
    from pipeline.common.versions import package_versions

    return package_versions()


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def pick_image(images: dict[tuple[str, int], Path], camera: str, px: int) -> Path | None:
    """The image of ``camera`` at ``px``; else its smallest size above ``px`` (downscaling keeps detail),
    else its largest; None when the camera has no image."""
    sizes = sorted(p for c, p in images if c == camera)
    if not sizes:
        return None
    larger = [p for p in sizes if p >= px]
    return images[(camera, larger[0] if larger else sizes[-1])]


def trial_view(reader: TrialReader, cfg: ScoreConfig) -> TrialView:
    """The frames of a trial (each step, then 'final' where it has one) with their images and clay."""
    frames = []
    steps = reader.steps()
    for st in steps:
        frames.append(Frame(st.index, pick_image(st.images, cfg.camera, cfg.image_px),
                            lambda st=st: step_clay(st.path, reader.root, cfg.clay)))
    if reader.has_final() or reader.final_images():
        last = steps[-1].path if steps else None
        frames.append(Frame("final", pick_image(reader.final_images(), cfg.camera, cfg.image_px),
                            lambda: final_clay(reader.root, last, cfg.clay)))
    return TrialView(reader, frames)


class TrialScorer:
    """Scores trials with one configuration; models are loaded once, on first use."""

    def __init__(self, cfg: ScoreConfig | None = None, *, warn: Callable[[str], None] | None = None):
        self.cfg = check_score_config(cfg or ScoreConfig())
        self.warn = warn or (lambda msg: print(msg, file=sys.stderr))
        self._weights: WeightsStatus | None = None
        self._clip = None
        self._pointclip = None
        self._llm: tuple[Any, str | None] | None = None
        self._options: dict[str, Any] = {}  # score name -> its settings, parsed once
        self._warned = False

    # --- models, loaded lazily ---------------------------------------------------------------
    @property
    def weights(self) -> WeightsStatus:
        if self._weights is None:
            self._weights = resolve_weights(self.cfg.clip)
            if not self._warned:
                if not self._weights.available:
                    self.warn(self._weights.reason)
                elif self._weights.random:
                    self.warn(f"CLIP {self.cfg.clip.model} has random weights: its scores exercise the code path "
                              "and mean nothing about the shapes")
                self._warned = True
        return self._weights

    def clip_scorer(self):
        """The ClipScorer, or None when the weights are not on this machine."""
        if self._clip is None and self.weights.available:
            from .clip_score import ClipScorer

            self._clip = ClipScorer(load_clip(self.cfg.clip, self.weights))
        return self._clip

    def pointclip_scorer(self):
        if self._pointclip is None and self.cfg.pointclip_enabled and self.clip_scorer() is not None:
            from .pointclip import PointClipScorer

            self._pointclip = PointClipScorer(self._clip, self.cfg.pointclip)
        return self._pointclip

    def options(self, score_name: str):
        """The settings of a score that declares its own (Score.options), as this scorer's config gives them."""
        if score_name not in self._options:
            self._options[score_name] = score_options(score_name, self.cfg.options.get(score_name))
        return self._options[score_name]

    def llm_backend(self) -> tuple[Any, str | None]:
        if self._llm is None:
            if self.cfg.llm.backend == "none":
                self._llm = (None, "LLM rating disabled (--llm none)")
            else:
                self._llm = make_rating_backend(self.cfg.llm)
        return self._llm

    # --- one trial ------------------------------------------------------------------------------
    def score(self, root: str | Path) -> dict:
        """Every registered score of the trial at ``root`` as the scores.json dict (nothing is written)."""
        t0 = time.perf_counter()
        reader = TrialReader(root)
        view = trial_view(reader, self.cfg)
        timings, blocks, summary, extra = {}, {}, {}, {}
        for score in SCORES:
            t = time.perf_counter()
            out = score.compute(self, view)
            if score.timing:
                timings[score.timing] = time.perf_counter() - t
            blocks[score.key] = out.block
            summary.update(out.summary)
            extra.update(out.extra)
        result = {
            "schema": SCHEMA_VERSION,
            "trial": reader.root.resolve().name,
            "prompt": reader.prompt,
            "shape": view.shape,
            "source": reader.source,
            "seed": reader.seed,
            "trial_status": reader.status,
            "summary": _summary(summary),
            "metrics": METRICS.records(),
            **blocks,
            "fits": [],
            **extra,
            "config": to_dict(self.cfg),
            "config_digest": config_digest(self.cfg),
            "scored_state": trial_state(reader),
            "versions": _versions(),
            "scored_at": _now(),
        }
        result["fits"] = trial_fits(result)
        timings["total_s"] = time.perf_counter() - t0
        result["timings"] = {k: round(v, 4) for k, v in timings.items()}
        return result


def _summary(values: dict) -> dict:
    """scores.json's summary: one value (or None) per registered metric, in the registry's order."""
    unknown = set(values) - set(METRICS.names())
    if unknown:  # a score computed here must have a metric record
        raise ValueError(f"summary values without a metric record: {sorted(unknown)}")
    return {name: values.get(name) for name in METRICS.names()}


def trial_state(reader: TrialReader) -> dict:
    """What of the trial was scored: its finished steps, whether final/ exists, its status."""
    return {"steps": [st.index for st in reader.steps()], "final": reader.has_final(), "status": reader.status}


def is_current(root: str | Path, cfg: ScoreConfig) -> bool:
    """True when the trial's scores.json was written with this config's digest, for the trial as it is now."""
    p = Path(root) / layout.SCORES_JSON
    if not p.is_file():
        return False
    try:
        old = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return (old.get("config_digest") == config_digest(check_score_config(cfg))
            and old.get("scored_state") == trial_state(TrialReader(root)))


def write_scores(root: str | Path, scores: dict) -> Path:
    """Write scores.json atomically into the trial."""
    path = Path(root) / layout.SCORES_JSON
    write_json(path, scores)
    return path


def score_trials(roots: Sequence[str | Path], cfg: ScoreConfig, *, force: bool = False, progress: bool = True,
                 warn: Callable[[str], None] | None = None) -> list[tuple[Path, str]]:
    """Score each trial and write its scores.json; returns [(root, 'scored' | 'skipped')].

    Every path is checked first (a path that is not a trial is an InputError before any work); a
    trial whose scores.json has this config's digest is skipped unless ``force``.
    """
    roots = [Path(r) for r in roots]
    if not roots:
        raise InputError("no trial directories given")
    for r in roots:
        TrialReader(r)
    scorer = TrialScorer(cfg, warn=warn)
    out: list[tuple[Path, str]] = []
    todo = [r for r in roots if force or not is_current(r, scorer.cfg)]
    for r in roots:
        if r not in todo:
            out.append((r, "skipped"))
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("scoring"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("{task.description}"))
    with Progress(*columns, disable=not progress, transient=False) as bar:
        task = bar.add_task("", total=len(todo))
        for r in todo:
            bar.update(task, description=r.name)
            write_scores(r, scorer.score(r))
            out.append((r, "scored"))
            bar.advance(task)
    order = {r: i for i, r in enumerate(roots)}
    return sorted(out, key=lambda x: order[x[0]])
