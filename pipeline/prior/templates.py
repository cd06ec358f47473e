"""The built-in template prior: match the prompt to a parametric template, apply modifiers, draw it.

Matching: an exact-name fast path (the prompt, less articles, filler and modifier words, is a
template name or alias; or it names a letter or digit: "the letter A", "number 7", "B"), else the
cosine similarity of all-MiniLM-L6-v2 embeddings between the prompt and each template's texts (its
"name: description" and each of its names and aliases), a template scoring its best text.

A match below MATCH_THRESHOLD is not good enough: ``check`` refuses it (NoTemplateMatch, exit 2,
naming the nearest templates) unless the user accepts the nearest (``--nearest``). The threshold is
calibrated on paraphrases of the templates and on prompts that match none
(pipeline/prior/calibration/, ``sculpt prior calibrate``; README "The template library").
"""

from __future__ import annotations

import math
import re
from functools import lru_cache

import numpy as np

from pipeline.common.errors import InputError

from .base import PriorResult, grid_to_metres
from .modifiers import MODIFIER_WORDS, apply_modifiers, find_modifiers, words
from .shapes import TEMPLATES, Lattice, Template

MIN_FRACTION = 0.3  # a cell is occupied when the template fills at least this share of it
MATCH_THRESHOLD = 0.63  # similarity a prompt needs: best F0.5 on the calibration prompts
NEAREST_SHOWN = 3  # templates a refusal names

NUMBER_WORDS = {"zero": "0", "one": "1", "two": "2", "three": "3", "four": "4", "five": "5", "six": "6",
                "seven": "7", "eight": "8", "nine": "9"}
_GLYPH = re.compile(r"^(?:(?:the|a|an)\s+)?(?:(?:capital|uppercase|lowercase|big|small)\s+)?"
                    r"(?:(letter|character|digit|number|numeral)\s+)?([a-z0-9]|"
                    + "|".join(NUMBER_WORDS) + r")(?:\s+(?:shape|shaped))?$")

FILLER = {"a", "an", "the", "shape", "shaped", "of", "in", "clay", "made", "make", "sculpt", "sculpture",
          "please", "model", "like", "with", "some", "one", "form", "figure", "object", "piece", "and"}


@lru_cache(maxsize=1)
def _lattice() -> Lattice:
    return Lattice()


def core_words(prompt: str) -> str:
    """The prompt less filler and modifier words: 'a tall line' -> 'line'."""
    return " ".join(w for w in words(prompt) if w not in FILLER and w not in MODIFIER_WORDS)


def glyph_template(prompt: str) -> str | None:
    """The letter or digit template a prompt names ("the letter A", "number seven", "7"), or None."""
    m = _GLYPH.match(" ".join(words(prompt)))
    if m is None:
        return None
    kind, ch = m.group(1), NUMBER_WORDS.get(m.group(2), m.group(2))
    if ch.isdigit() != (kind in ("digit", "number", "numeral")) and kind is not None:
        return None  # "the letter 7", "number b"
    if ch in NUMBER_WORDS.values() and kind is None and m.group(2) in NUMBER_WORDS:
        return None  # a bare "one" or "seven" is not asked for as a glyph
    for name in ((f"digit_{ch}",) if ch.isdigit() else (f"letter_{ch}", ch)):
        if name in TEMPLATES:
            return name
    return None


class NoTemplateMatch(InputError):
    """No template of the library matches the prompt well enough (the refusal; exit 2)."""


def _aliases() -> dict[str, str]:
    out = {}
    for t in TEMPLATES.values():
        for a in (t.name, t.name.replace("_", " "), *t.aliases):
            out.setdefault(" ".join(words(a)), t.name)
    return out


ARTICLES = {"a", "an", "the"}


def _exact(prompt: str) -> str | None:
    """The template a prompt names: its words less articles ('a stick figure'), else its core words
    ('a tall house')."""
    names = _aliases()
    whole = " ".join(w for w in words(prompt) if w not in ARTICLES)
    return names.get(whole) or names.get(core_words(prompt))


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

    def __init__(self, threshold: float = MATCH_THRESHOLD):
        self.threshold = float(threshold)
        self._names = list(TEMPLATES)
        self._texts: list[str] = []
        self._owner: list[int] = []  # template index of each text
        for n, t in enumerate(TEMPLATES.values()):
            texts = [f"{t.name.replace('_', ' ')}: {t.description}", t.name.replace("_", " "), *t.aliases]
            for text in dict.fromkeys(texts):
                self._texts.append(text)
                self._owner.append(n)

    def names(self) -> list[str]:
        return list(self._names)

    def ranked(self, prompt: str) -> list[tuple[str, float]]:
        """Every template with its score in [0, 1] for ``prompt``, best first; an exact name or alias (or
        a named letter or digit) scores 1 and is ranked alone, without loading the model."""
        if not isinstance(prompt, str) or not prompt.strip():
            raise InputError("the shape prompt is empty", field="prompt", value=prompt)
        exact = glyph_template(prompt) or glyph_template(core_words(prompt)) or _exact(prompt)
        if exact is not None:
            return [(exact, 1.0)]
        from . import embedding

        sims = embedding.embed_cached(self._texts) @ embedding.embed([prompt.strip()])[0]
        best = np.full(len(self._names), -1.0)
        np.maximum.at(best, np.asarray(self._owner), sims)
        order = np.argsort(-best, kind="stable")
        return [(self._names[i], float(max(0.0, min(1.0, best[i])))) for i in order]

    def match(self, prompt: str) -> tuple[str, float]:
        """(template name, score in [0, 1]) of the best template for ``prompt``, however poor."""
        return self.ranked(prompt)[0]

    def check(self, prompt: str, nearest: bool = False) -> dict:
        """How the prompt's template was accepted, for plan.json: {"template", "score", "threshold",
        "accepted": "exact" | "match" | "nearest"}. Below the threshold, without ``nearest``, raises
        NoTemplateMatch naming the nearest templates and what else can plan the prompt."""
        ranked = self.ranked(prompt)
        name, score = ranked[0]
        out = {"template": name, "score": round(score, 4), "threshold": self.threshold}
        if score >= 1.0:
            return {**out, "accepted": "exact"}
        if score >= self.threshold:
            return {**out, "accepted": "match"}
        if nearest:
            return {**out, "accepted": "nearest"}
        # scores rounded down, so a score just below the threshold never prints as reaching it
        shown = ", ".join(f"{n} {math.floor(s * 1000) / 1000:.3f}" for n, s in ranked[:NEAREST_SHOWN])
        raise NoTemplateMatch(
            f"no shape in the template library matches {prompt.strip()!r} well enough (threshold "
            f"{self.threshold:.2f}; nearest: {shown}). Use --nearest to sculpt the nearest anyway, an LLM "
            "backend (--llm openai|gemini|gguf) for a plan of its own, or --prior point_e with Point-E's weights")

    def __call__(self, prompt: str, seed: int = 0) -> PriorResult:
        """The shape guess for ``prompt``: the best template, however poor (``check`` is the gate;
        deterministic, ``seed`` is unused by templates)."""
        name, score = self.match(prompt)
        t = TEMPLATES[name]
        mods = find_modifiers(prompt)
        params = apply_modifiers(t.defaults, mods, t.limits)
        cloud, occ = draw(t, params)
        from .goal import template_solid

        return PriorResult(cloud=cloud, occupancy=occ, name=name, params={**params, "modifiers": mods},
                           score=score, backend=self.name, solid=template_solid(t.build, params))
