"""The item bundle: each trial's final rater image under an opaque id, with a server-side manifest.

Layout of a bundle folder::

    BUNDLE/manifest.json     format, version, build config, command, versions, and the items:
                             {id, image, kind, shape, prompt, source, trial, expected, instruction}
    BUNDLE/images/<id>.png   the image a rater sees (pixels re-encoded: no metadata travels along)

Item ids are random tokens drawn from a seeded generator after the items are shuffled, so neither
an id nor an image file name (nor the order of either) tells the source, the shape or the trial.
The manifest stays on the server; the rater page shows only the image and the shape word.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Sequence

import numpy as np

from pipeline.common.config import to_dict
from pipeline.common.errors import InputError
from pipeline.common.io import read_json, write_json
from pipeline.common.seeding import make_rng
from pipeline.trial import TrialReader, image_name

MANIFEST = "manifest.json"
IMAGES_DIR = "images"
FORMAT = "claysculpt-survey-bundle"
VERSION = 1
KINDS = ("shape", "attention")
ATTENTION_SOURCE = "attention-check"
ID_HEX = 12  # characters of hex in an item id (48 random bits)


@dataclass
class BuildConfig:
    """How a bundle is built (stored in its manifest)."""

    camera: str = "iso"  # which final view raters see: final/view_<camera>_<px>.png
    px: int = 512  # size of that view in pixels
    seed: int = 0  # seeds the item ids, the attention checks and every rater's item order
    attention_checks: int = 0  # attention-check items added (an image asking for a given rating)
    platform: str = "none"  # "none" | "prolific" | "mturk": where raters come from (survey_app.crowd)
    completion_code: str | None = None  # shown on the end page (required with a platform)
    completion_url: str | None = None  # where the end page sends raters (Prolific's by default)
    failed_check_code: str | None = None  # the code for a rater who failed an attention check
    items_per_rater: int | None = None  # K shape items per rater, balanced (None: all); attention items on top
    assignment_timeout_s: float = 3600.0  # an unfinished rater idle this long releases their unanswered items


@dataclass
class Item:
    """One survey item. ``kind`` is 'shape' (a trial's image) or 'attention' (choose ``expected``)."""

    id: str
    image: str  # file name inside BUNDLE/images
    shape: str  # the word the prompt question names
    prompt: str
    source: str  # 'pipeline', 'oracle', another label, or 'attention-check'
    trial: str  # trial directory ('' for attention checks)
    kind: str = "shape"
    expected: int | None = None  # attention checks: the rating the instruction asks for
    instruction: str | None = None  # attention checks: the instruction drawn in the image


@dataclass
class Bundle:
    """A loaded bundle: its folder, build config and items (in manifest order, sorted by id)."""

    root: Path
    config: BuildConfig
    items: list[Item] = field(default_factory=list)

    @property
    def seed(self) -> int:
        return self.config.seed

    def image_path(self, item: Item) -> Path:
        return self.root / IMAGES_DIR / item.image

    def item(self, item_id: str) -> Item:
        for it in self.items:
            if it.id == item_id:
                return it
        raise InputError("unknown item", file=str(self.root / MANIFEST), field="id", value=item_id)


# --- building ---------------------------------------------------------------------------------------

def _load_rater_image(path: Path, px: int) -> np.ndarray:
    """(px, px, 3) uint8 pixels of a rater image; any other size or a broken file is an InputError."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            img = np.asarray(im.convert("RGB"))
    except (OSError, UnidentifiedImageError) as e:
        raise InputError(f"cannot read the image: {e}", file=str(path)) from None
    if max(img.shape[:2]) != px:
        raise InputError(f"rater image must be {px} px on its longer side, is {img.shape[1]}x{img.shape[0]}",
                         file=str(path))
    return img


def _save_png(path: Path, img: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(img).save(path, format="PNG")  # fresh encode: no text chunks, no source hints


def attention_image(instruction: str, px: int = 512, seed: int = 0) -> np.ndarray:
    """(px, px, 3) uint8: a plain card with ``instruction`` written large, for an attention check."""
    from PIL import Image, ImageDraw, ImageFont

    rng = make_rng(seed, "attention-card")
    base = np.array([236, 232, 224]) + rng.integers(-6, 7, size=3)
    im = Image.new("RGB", (px, px), tuple(int(c) for c in base))
    draw = ImageDraw.Draw(im)
    size = max(12, px // 16)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # very old Pillow: a fixed bitmap font
        font = ImageFont.load_default()
    words, lines, line = instruction.split(), [], ""
    for w in words:
        candidate = f"{line} {w}".strip()
        if draw.textlength(candidate, font=font) > px * 0.8 and line:
            lines.append(line)
            line = w
        else:
            line = candidate
    lines.append(line)
    height = size * 1.4 * len(lines)
    y = (px - height) / 2
    for text in lines:
        x = (px - draw.textlength(text, font=font)) / 2
        draw.text((x, y), text, fill=(40, 40, 48), font=font)
        y += size * 1.4
    return np.asarray(im)


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _validate(cfg: BuildConfig, n_shapes: int | None = None) -> None:
    """Check a build config (errors name the `sculpt survey build` flag); ``n_shapes``: the number of
    shape items, which ``items_per_rater`` may not exceed."""
    import math
    import re

    from .crowd import check_platform_config

    if not re.fullmatch(r"[a-z0-9]+", str(cfg.camera)):
        raise InputError("camera names are lower-case letters and digits", field="camera", value=cfg.camera)
    if int(cfg.px) <= 0:
        raise InputError("image size must be positive", field="px", value=cfg.px)
    if int(cfg.attention_checks) < 0:
        raise InputError("must be 0 or more", field="attention-checks", value=cfg.attention_checks)
    check_platform_config(cfg)
    k = cfg.items_per_rater
    if k is not None:
        if not _is_int(k) or k < 1:
            raise InputError("must be a whole number, 1 or more", field="items-per-rater", value=k)
        if n_shapes is not None and k > n_shapes:
            raise InputError(f"is more than the {n_shapes} shape items", field="items-per-rater", value=k)
    t = cfg.assignment_timeout_s
    if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t) or t <= 0:
        raise InputError("must be a number of seconds above 0", field="assignment-timeout", value=t)


def build_bundle(trials: Sequence[str | os.PathLike], out: str | os.PathLike, cfg: BuildConfig | None = None,
                 *, command: list[str] | None = None) -> Bundle:
    """Build a bundle in ``out`` (which must not exist or be empty) from trial directories.

    Every trial is checked before anything is written, and the bundle is written into a temporary
    folder renamed to ``out`` at the end, so a bad trial leaves nothing behind.
    """
    from .crowd import default_completion_url

    cfg = cfg or BuildConfig()
    _validate(cfg, n_shapes=len(trials) if trials else None)
    if cfg.completion_url is None and default_completion_url(cfg):
        cfg = dataclasses.replace(cfg, completion_url=default_completion_url(cfg))  # recorded in the manifest
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError("already exists and is not empty; choose another --out", file=str(out))
    if not trials:
        raise InputError("no trial directories given")
    name = image_name(cfg.camera, cfg.px)
    sources: list[tuple[TrialReader, Path]] = []
    seen: set[Path] = set()
    for t in trials:
        path = Path(t).resolve()
        if path in seen:
            raise InputError("trial given twice", file=str(t))
        seen.add(path)
        reader = TrialReader(path)
        image = reader.final_images().get((cfg.camera, int(cfg.px)))
        if image is None:
            raise InputError(f"trial has no final {cfg.px} px rater image (final/{name})", file=str(t))
        sources.append((reader, image))
    pixels = [_load_rater_image(image, int(cfg.px)) for _, image in sources]

    rng = make_rng(cfg.seed, "survey-bundle")
    entries: list[dict] = []
    for (reader, _), img in zip(sources, pixels):
        entries.append(dict(kind="shape", shape=reader.shape, prompt=reader.prompt, source=reader.source,
                            trial=str(reader.root), expected=None, instruction=None, pixels=img))
    shapes = sorted({e["shape"] for e in entries})
    for k in range(int(cfg.attention_checks)):
        value = int(rng.integers(1, 6))
        text = f"Attention check: please choose {value} for both questions about this image."
        entries.append(dict(kind="attention", shape=shapes[int(rng.integers(len(shapes)))], prompt="",
                            source=ATTENTION_SOURCE, trial="", expected=value, instruction=text,
                            pixels=attention_image(text, int(cfg.px), seed=cfg.seed * 1000 + k)))
    order = rng.permutation(len(entries))
    ids: set[str] = set()
    items: list[Item] = []
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.partial-"))
    try:
        (tmp / IMAGES_DIR).mkdir()
        for i in order:
            e = entries[int(i)]
            token = rng.bytes(ID_HEX // 2).hex()
            while token in ids:
                token = rng.bytes(ID_HEX // 2).hex()
            ids.add(token)
            _save_png(tmp / IMAGES_DIR / f"{token}.png", e.pop("pixels"))
            items.append(Item(id=token, image=f"{token}.png", **e))
        items.sort(key=lambda it: it.id)
        write_json(tmp / MANIFEST, {
            "format": FORMAT,
            "version": VERSION,
            "config": to_dict(cfg),
            "created_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "command": command if command is not None else sys.argv,
            "items": [to_dict(it) for it in items],
        })
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Bundle(root=out, config=cfg, items=items)


# --- loading ----------------------------------------------------------------------------------------

def load_bundle(root: str | os.PathLike) -> Bundle:
    """Load a bundle folder; a missing manifest, an unknown format or a missing image is an InputError."""
    from pipeline.common.config import from_dict

    root = Path(root)
    manifest = root / MANIFEST
    if not manifest.is_file():
        raise InputError("is not a survey bundle (no manifest.json); make one with `sculpt survey build`",
                         file=str(root))
    data = read_json(manifest)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"not a survey bundle manifest (format should be '{FORMAT}')", file=str(manifest),
                         field="format", value=data.get("format") if isinstance(data, dict) else None)
    if data.get("version") != VERSION:
        raise InputError(f"unsupported bundle version (this code reads {VERSION})", file=str(manifest),
                         field="version", value=data.get("version"))
    cfg = from_dict(BuildConfig, data.get("config", {}), source=f"{manifest}:config")
    items = []
    for n, raw in enumerate(data.get("items", [])):
        item = from_dict(Item, raw, source=f"{manifest}:items[{n}]")
        if item.kind not in KINDS:
            raise InputError(f"kind must be one of {', '.join(KINDS)}", file=str(manifest),
                             field=f"items[{n}].kind", value=item.kind)
        if not (root / IMAGES_DIR / item.image).is_file():
            raise InputError("image file is missing", file=str(root / IMAGES_DIR / item.image))
        items.append(item)
    if not items:
        raise InputError("bundle has no items", file=str(manifest))
    try:
        _validate(cfg, n_shapes=sum(1 for it in items if it.kind == "shape"))
    except InputError as e:
        raise InputError(f"bad build config: {e}", file=str(manifest)) from None
    return Bundle(root=root, config=cfg, items=items)
