"""Words in a prompt that change a template's parameters ("a tall line", "a thin column").

Each modifier is a list of (parameter, factor or value) rules; a rule applies to a template that has
that parameter, others are skipped; when none applies, the modifier's FALLBACK rules are tried. ``=`` sets a value, ``*`` multiplies. Parameters are then clipped
to their valid range (sizes 0.5..5 cells), so every result still fits the grid.
"""

from __future__ import annotations

import re

# modifier word -> [(param, op, amount), ...]
MODIFIERS: dict[str, list[tuple[str, str, float]]] = {
    "tall": [("height", "*", 2.0)],
    "high": [("height", "*", 2.0)],
    "short": [("length", "*", 0.67)],
    "long": [("length", "*", 1.67)],
    "thick": [("thickness", "*", 2.0), ("radius", "*", 1.3)],
    "fat": [("thickness", "*", 2.0), ("radius", "*", 1.3)],
    # thinner across, the same length: the plan keeps its cells (a ball is a cell wide) and the smooth
    # goal, scaled to the balls' volume, comes out thinner and longer (pipeline.prior.goal)
    "thin": [("thickness", "*", 0.5), ("radius", "*", 0.6)],
    "narrow": [("thickness", "*", 0.5), ("width", "*", 0.6), ("radius", "*", 0.6)],
    "wide": [("width", "*", 1.67), ("thickness", "*", 2.0), ("radius", "*", 1.3)],
    "broad": [("width", "*", 1.67), ("thickness", "*", 2.0)],
    "curved": [("curvature", "=", 1.0)],
    "bent": [("curvature", "=", 1.0)],
    "wavy": [("curvature", "=", 1.0)],
    "straight": [("curvature", "=", 0.0)],
    "flat": [("height", "=", 1.0)],
    "low": [("height", "*", 0.5)],
    "small": [("length", "*", 0.6), ("width", "*", 0.6), ("height", "*", 0.6), ("radius", "*", 0.7)],
    "tiny": [("length", "*", 0.4), ("width", "*", 0.4), ("height", "*", 0.4), ("radius", "*", 0.5)],
    "little": [("length", "*", 0.6), ("width", "*", 0.6), ("height", "*", 0.6), ("radius", "*", 0.7)],
    "big": [("length", "*", 1.4), ("width", "*", 1.4), ("height", "*", 1.4), ("radius", "*", 1.3)],
    "large": [("length", "*", 1.4), ("width", "*", 1.4), ("height", "*", 1.4), ("radius", "*", 1.3)],
    "huge": [("length", "*", 2.0), ("width", "*", 2.0), ("height", "*", 2.0), ("radius", "*", 1.5)],
}

# words people type for a modifier: each means the modifier it names
SYNONYMS: dict[str, str] = {
    "skinny": "thin", "slim": "thin", "slender": "thin", "thinner": "thin",
    "elongated": "long", "lengthy": "long", "extended": "long", "longer": "long", "stretched": "long",
    "towering": "tall", "lofty": "tall", "taller": "tall",
    "stubby": "short", "shorter": "short",
    "chunky": "thick", "thicker": "thick", "stout": "thick",
    "wiggly": "curved", "squiggly": "curved", "curvy": "curved", "bendy": "curved", "arched": "curved",
    "mini": "small", "miniature": "small", "smaller": "small",
    "giant": "big", "enormous": "huge", "bigger": "big", "larger": "large",
    "flattened": "flat",
}
MODIFIER_WORDS = frozenset(MODIFIERS) | frozenset(SYNONYMS)  # every word find_modifiers reads

# used when none of a modifier's rules applied to the template ("a short column" is a low one)
FALLBACK: dict[str, list[tuple[str, str, float]]] = {
    "short": [("height", "*", 0.5)],
    "long": [("width", "*", 1.67), ("height", "*", 1.5)],
    "thin": [("width", "*", 0.6)],
}

# clip ranges per parameter (cells, or unitless)
RANGES = {"curvature": (0.0, 1.5), "inner": (0.2, 0.9), "petals": (3.0, 6.0), "steps": (2.0, 5.0),
          "centre_height": (0.0, 3.0), "fin_height": (0.0, 3.0), "seat_height": (1.0, 3.0),
          "back_height": (1.0, 3.0)}
SIZE_RANGE = (0.5, 5.0)

_WORD = re.compile(r"[a-z0-9]+")


def words(prompt: str) -> list[str]:
    return _WORD.findall(prompt.lower())


def find_modifiers(prompt: str) -> list[str]:
    """The modifiers ``prompt`` asks for (synonyms as the modifier they mean), in order, each once."""
    out = []
    for w in words(prompt):
        m = SYNONYMS.get(w, w)
        if m in MODIFIERS and m not in out:
            out.append(m)
    return out


def apply_modifiers(defaults: dict, mods: list[str], limits: dict | None = None) -> dict:
    """A copy of ``defaults`` with the modifiers applied and every parameter clipped to its range
    (``limits`` {param: (lo, hi)} overrides RANGES for one template)."""
    p = dict(defaults)
    for m in mods:
        rules = [r for r in MODIFIERS[m] if r[0] in p] or [r for r in FALLBACK.get(m, []) if r[0] in p]
        for name, op, amount in rules:
            p[name] = amount if op == "=" else p[name] * amount
    for name, v in p.items():
        lo, hi = (limits or {}).get(name) or RANGES.get(name, SIZE_RANGE)
        p[name] = round(float(min(max(v, lo), hi)), 3)
    return p
