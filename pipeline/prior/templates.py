"""The built-in template prior: match the prompt to a parametric template, apply modifiers, draw it.

Matching: an exact-name fast path (the prompt, less articles, filler and modifier words, is a
template name or alias), else cosine similarity of all-MiniLM-L6-v2 embeddings between the prompt
and each template's "name: description" text.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pipeline.common.errors import InputError

from .base import PriorResult, grid_to_metres
from .modifiers import MODIFIERS, apply_modifiers, find_modifiers, words
from .shapes import TEMPLATES, Lattice, Template

MIN_FRACTION = 0.3  # a cell is occupied when the template fills at least this share of it

FILLER = {"a", "an", "the", "shape", "shaped", "of", "in", "clay", "made", "make", "sculpt", "sculpture",
          "please", "model", "like", "with", "some", "one", "form", "figure", "object", "piece", "and"}


@lru_cache(maxsize=1)
def _lattice() -> Lattice:
    return Lattice()


def core_words(prompt: str) -> str:
    """The prompt less filler and modifier words: 'a tall line' -> 'line'."""
    return " ".join(w for w in words(prompt) if w not in FILLER and w not in MODIFIERS)


def _aliases() -> dict[str, str]:
    out = {}
    for t in TEMPLATES.values():
        for a in (t.name, t.name.replace("_", " "), *t.aliases):
            out.setdefault(" ".join(words(a)), t.name)
    return out


def draw(template: Template, params: dict) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``template`` with ``params``: cloud (N, 3) float32 metres, occupancy (5, 5, 5) bool."""
    L = _lattice()
    mask = template.build(L, params)
    pts = L.points()[mask]
    if len(pts) == 0:
        raise InputError(f"template '{template.name}' with these parameters is empty", value=params)
    counts = mask.reshape((5, L.sub, 5, L.sub, 5, L.sub)).sum(axis=(1, 3, 5))
    occ = counts >= MIN_FRACTION * L.sub ** 3
    return grid_to_metres(pts), occ


class TemplatePrior:
    """Text-to-shape prior from the built-in template library (the offline default)."""

    name = "templates"

    def __init__(self, min_score: float = 0.0):
        self.min_score = float(min_score)
        self._texts = [f"{t.name.replace('_', ' ')}: {t.description}" for t in TEMPLATES.values()]
        self._names = list(TEMPLATES)

    def names(self) -> list[str]:
        return list(self._names)

    def match(self, prompt: str) -> tuple[str, float]:
        """(template name, score in [0, 1]) for ``prompt``; exact names score 1 without the model."""
        if not isinstance(prompt, str) or not prompt.strip():
            raise InputError("the shape prompt is empty", field="prompt", value=prompt)
        core = core_words(prompt)
        aliases = _aliases()
        if core in aliases:
            return aliases[core], 1.0
        from . import embedding

        desc = embedding.embed_cached(self._texts)
        q = embedding.embed([prompt.strip()])[0]
        sims = desc @ q
        best = int(np.argmax(sims))
        return self._names[best], float(max(0.0, min(1.0, sims[best])))

    def __call__(self, prompt: str, seed: int = 0) -> PriorResult:
        """The shape guess for ``prompt`` (deterministic; ``seed`` is unused by templates)."""
        name, score = self.match(prompt)
        if score < self.min_score:
            raise InputError(f"no template matches well enough (best '{name}' at {score:.2f} < {self.min_score})",
                             field="prompt", value=prompt)
        t = TEMPLATES[name]
        mods = find_modifiers(prompt)
        params = apply_modifiers(t.defaults, mods, t.limits)
        cloud, occ = draw(t, params)
        from .goal import template_solid

        return PriorResult(cloud=cloud, occupancy=occ, name=name, params={**params, "modifiers": mods},
                           score=score, backend=self.name, solid=template_solid(t.build, params))
