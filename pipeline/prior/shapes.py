"""Parametric shape templates: each is a function of its parameters drawing a solid on a fine lattice.

Coordinates are continuous grid units: cell (i, j, k) spans [i, i+1] x [j, j+1] x [k, k+1], the grid
is [0, 5]^3, z up, k = 0 on the table. A template returns a boolean mask over the lattice points;
``pipeline.prior.templates`` turns it into a dense cloud (metres) and a (5, 5, 5) occupancy.
Sizes are in cells. Shapes are built to stand under gravity on the grid (every layer rests on the one
below), because the planner can only place supported cells.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pipeline.world.base import GRID_CELLS

SUB = 4  # lattice points per cell edge
C = GRID_CELLS / 2  # grid centre, 2.5


class Lattice:
    """The fine lattice: X, Y, Z are (M,) float64 grid coordinates of the points (M = (5*SUB)^3)."""

    def __init__(self, sub: int = SUB):
        n = GRID_CELLS * sub
        ax = (np.arange(n) + 0.5) / sub
        X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
        self.sub = sub
        self.X, self.Y, self.Z = X.ravel(), Y.ravel(), Z.ravel()

    def points(self) -> np.ndarray:
        return np.stack([self.X, self.Y, self.Z], axis=1)


def centre_for(size: float) -> float:
    """Centre coordinate for an extent of ``size`` cells so its ends fall on cell borders:
    2.5 for odd sizes (and sizes under 2), 2.0 for even ones."""
    r = int(round(size))
    return 2.0 if (r >= 2 and r % 2 == 0) else C


def span(size: float, centre: float | None = None) -> tuple[float, float]:
    c = centre_for(size) if centre is None else centre
    return c - size / 2, c + size / 2


# --- primitives (all take the lattice L, return (M,) bool) -----------------------------------------

def box(L: Lattice, x: tuple, y: tuple, z: tuple) -> np.ndarray:
    return ((L.X >= x[0]) & (L.X <= x[1]) & (L.Y >= y[0]) & (L.Y <= y[1]) & (L.Z >= z[0]) & (L.Z <= z[1]))


def disc(L: Lattice, cx: float, cy: float, r: float, z: tuple, r_in: float = 0.0) -> np.ndarray:
    d = np.hypot(L.X - cx, L.Y - cy)
    return (d <= r) & (d >= r_in) & (L.Z >= z[0]) & (L.Z <= z[1])


def polyline(L: Lattice, pts: np.ndarray, half_width: float, z: tuple) -> np.ndarray:
    """Points within ``half_width`` (in x-y) of the polyline ``pts`` (P, 2), between heights z."""
    pts = np.asarray(pts, dtype=np.float64)
    P = np.stack([L.X, L.Y], axis=1)
    best = np.full(len(P), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.linalg.norm(P - (a + t[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return (best <= half_width) & (L.Z >= z[0]) & (L.Z <= z[1])


def polygon(L: Lattice, verts: np.ndarray, z: tuple) -> np.ndarray:
    """Points inside the x-y polygon ``verts`` (V, 2) (even-odd rule), between heights z."""
    verts = np.asarray(verts, dtype=np.float64)
    x, y = L.X, L.Y
    inside = np.zeros(len(x), dtype=bool)
    for (x0, y0), (x1, y1) in zip(verts, np.roll(verts, -1, axis=0)):
        cond = (y0 > y) != (y1 > y)
        xs = x0 + (y - y0) * (x1 - x0) / np.where(y1 - y0 == 0, 1e-12, y1 - y0)
        inside ^= cond & (x < xs)
    return inside & (L.Z >= z[0]) & (L.Z <= z[1])


# --- the templates ---------------------------------------------------------------------------------

@dataclass
class Template:
    """A named parametric shape. ``build(L, p)`` draws it; ``defaults`` are its parameters in cells."""

    name: str
    description: str
    build: Callable[[Lattice, dict], np.ndarray]
    defaults: dict = field(default_factory=dict)
    aliases: tuple[str, ...] = ()
    limits: dict = field(default_factory=dict)  # parameter -> (lo, hi) overriding modifiers.RANGES


def _x(L, p):
    h, t, n = p["height"], p["thickness"], p["length"] / 2
    a = polyline(L, [[C - n, C - n], [C + n, C + n]], t / 2, (0, h))
    b = polyline(L, [[C - n, C + n], [C + n, C - n]], t / 2, (0, h))
    return a | b


def _line(L, p):
    """Along x, up to the grid's side (5 cells): a long line stays one row of touching balls."""
    length, t, h, curv = p["length"], p["thickness"], p["height"], p["curvature"]
    x0, x1 = span(length)
    yc = centre_for(t)
    xs = np.linspace(x0 + 0.5, x1 - 0.5, 25) if length > 1 else np.array([C, C])
    half = max((x1 - x0) / 2 - 0.5, 1e-6)
    mid = (x0 + x1) / 2
    ys = yc - curv + curv * (1 - ((xs - mid) / half) ** 2)  # an arc: ends one cell lower than the middle
    pts = np.stack([xs, ys], axis=1)
    return polyline(L, pts, t / 2, (0, h)) & (L.X >= x0) & (L.X <= x1)


def _flower(L, p):
    h, r, n, size = p["height"], p["petal_size"], int(round(p["petals"])), p["radius"]
    out = disc(L, C, C, 0.75, (0, h + p["centre_height"]))
    for a in np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi / 2:
        out |= disc(L, C + size * np.cos(a), C + size * np.sin(a), r, (0, h))
    return out


def _column(L, p):
    return disc(L, C, C, p["radius"], (0, p["height"]))


def _pyramid(L, p):
    w, H = p["width"], p["height"]
    half = w / 2 * (1 - np.floor(L.Z) / H)  # stepped: each layer one size smaller
    return (np.abs(L.X - C) <= half) & (np.abs(L.Y - C) <= half) & (L.Z <= H)


def _airplane(L, p):
    length, span_w, t = p["length"], p["wingspan"], p["thickness"]
    y0, y1 = span(length)
    body = box(L, (C - t / 2, C + t / 2), (y0, y1), (0, 1))
    wing = box(L, span(span_w), (y1 - 2, y1 - 1), (0, 1))
    tail = box(L, span(p["tail_span"]), (y0, y0 + 1), (0, 1))
    fin = box(L, (C - t / 2, C + t / 2), (y0, y0 + 1), (0, 1 + p["fin_height"]))
    return body | wing | tail | fin


def _chair(L, p):
    x = span(p["width"])
    y0, y1 = span(p["depth"])
    seat = box(L, x, (y0, y1), (0, p["seat_height"]))
    back = box(L, x, (y0, y0 + p["thickness"]), (0, p["seat_height"] + p["back_height"]))
    return seat | back


def _pottery(L, p):
    r, H, wall = p["radius"], p["height"], p["thickness"]
    base = disc(L, C, C, r, (0, 1))
    walls = disc(L, C, C, r, (1, H), r_in=max(r - wall, 0.0))
    return base | walls


def _ring(L, p):
    return disc(L, C, C, p["radius"], (0, p["height"]), r_in=max(p["radius"] - p["thickness"], 0.0))


def _triangle(L, p):
    w = p["width"]
    x0, x1 = span(w)
    y0, y1 = span(p["length"])
    return polygon(L, [[x0, y0], [x1, y0], [(x0 + x1) / 2, y1]], (0, p["height"]))


def _star(L, p):
    R, r = p["radius"], p["radius"] * p["inner"]
    ang = np.pi / 2 + np.arange(10) * np.pi / 5
    rad = np.where(np.arange(10) % 2 == 0, R, r)
    verts = np.stack([C + rad * np.cos(ang), C + rad * np.sin(ang)], axis=1)
    return polygon(L, verts, (0, p["height"]))


def _cube(L, p):
    s = p["width"]
    return box(L, span(s), span(s), (0, p["height"]))


def _plus(L, p):
    n, t, h = p["length"], p["thickness"], p["height"]
    return box(L, span(n), span(t), (0, h)) | box(L, span(t), span(n), (0, h))


def _letter_l(L, p):
    x0, x1 = span(p["width"])
    y0, y1 = span(p["length"])
    t = p["thickness"]
    return box(L, (x0, x0 + t), (y0, y1), (0, p["height"])) | box(L, (x0, x1), (y0, y0 + t), (0, p["height"]))


def _letter_t(L, p):
    x0, x1 = span(p["width"])
    y0, y1 = span(p["length"])
    t = p["thickness"]
    return box(L, (x0, x1), (y1 - t, y1), (0, p["height"])) | box(L, span(t), (y0, y1), (0, p["height"]))


def _snake(L, p):
    x0, x1 = span(p["length"])
    xs = np.linspace(x0 + 0.5, x1 - 0.5, 40)
    ys = C + p["curvature"] * 1.5 * np.sin((xs - x0 - 0.5) / max(x1 - x0 - 1, 1e-6) * 2 * np.pi)
    return polyline(L, np.stack([xs, ys], 1), p["thickness"] / 2, (0, p["height"]))


def _tower(L, p):
    base = box(L, span(p["width"]), span(p["width"]), (0, 1))
    return base | disc(L, C, C, p["radius"], (0, p["height"]))


def _wall(L, p):
    return box(L, span(p["length"]), span(p["thickness"]), (0, p["height"]))


def _stairs(L, p):
    n = int(round(p["steps"]))
    x0, x1 = span(p["length"])
    y = span(p["width"])
    run = (x1 - x0) / max(n, 1)
    out = np.zeros(len(L.X), dtype=bool)
    for s in range(n):
        out |= box(L, (x0 + s * run, x1), y, (0, (s + 1) * p["height"] / n))
    return out


def _heart(L, p):
    s = p["radius"]
    lobes = disc(L, C - s * 0.55, C + 0.5, s * 0.75, (0, p["height"])) | disc(L, C + s * 0.55, C + 0.5, s * 0.75,
                                                                             (0, p["height"]))
    tip = polygon(L, [[C - s * 1.25, C + 0.4], [C + s * 1.25, C + 0.4], [C, C - 2.0]], (0, p["height"]))
    return lobes | tip


def _bowl(L, p):
    r = p["radius"]
    base = disc(L, C, C, r * 0.6, (0, 1))
    walls = disc(L, C, C, r * 0.6, (1, p["height"]), r_in=max(r * 0.6 - p["thickness"], 0.0))
    return base | walls


def _ball(L, p):
    """A ball as clay makes one: a hemisphere on a short cylinder of the same radius (nothing overhangs)."""
    r = p["radius"]
    top = np.sqrt((L.X - C) ** 2 + (L.Y - C) ** 2 + (L.Z - r) ** 2) <= r
    return top | disc(L, C, C, r, (0, r))


TEMPLATES: dict[str, Template] = {t.name: t for t in [
    # the paper's eight
    Template("x", "the letter X: two straight bars crossing diagonally, lying flat", _x,
             {"length": 5.0, "thickness": 0.7, "height": 1.0}, ("cross x", "letter x", "x shape", "an x")),
    Template("line", "a straight line: one long thin bar or rod lying flat on the table", _line,
             {"length": 4.0, "thickness": 1.0, "height": 1.0, "curvature": 0.0}, ("bar", "rod", "stick", "straight line"),
             {"length": (1.0, 5.0)}),
    Template("flower", "a flower with round petals around a centre, lying flat", _flower,
             {"height": 1.0, "petal_size": 0.8, "petals": 5.0, "radius": 1.6, "centre_height": 1.0},
             ("daisy", "blossom")),
    Template("column", "a column: an upright round pillar standing tall", _column,
             {"radius": 1.2, "height": 4.0}, ("pillar", "cylinder", "post")),
    Template("pyramid", "a pyramid: a square base narrowing in steps to a point at the top", _pyramid,
             {"width": 5.0, "height": 3.0}, ("ziggurat",)),
    Template("airplane", "an airplane: a long fuselage with wide wings, a tail and a tail fin", _airplane,
             {"length": 5.0, "wingspan": 5.0, "tail_span": 3.0, "thickness": 1.0, "fin_height": 1.0},
             ("plane", "aeroplane", "jet", "aircraft")),
    Template("chair", "a chair: a square seat with an upright backrest", _chair,
             {"width": 3.0, "depth": 3.0, "seat_height": 2.0, "back_height": 2.0, "thickness": 1.0},
             ("seat", "stool with back")),
    Template("pottery", "pottery: a round vase or pot with a base and upright hollow walls", _pottery,
             {"radius": 1.6, "height": 4.0, "thickness": 0.9}, ("vase", "pot", "jar", "urn")),
    # everyday shapes
    Template("ring", "a ring or circle: a round loop with a hole in the middle, lying flat", _ring,
             {"radius": 2.3, "thickness": 1.0, "height": 1.0}, ("circle", "donut", "doughnut", "loop")),
    Template("triangle", "a flat triangle with three corners", _triangle,
             {"width": 5.0, "length": 4.0, "height": 1.0}, ("wedge",),
             {"width": (3.0, 5.0), "length": (2.0, 5.0)}),  # smaller, its tip is less than a third of a cell
    Template("star", "a five-pointed star lying flat", _star,
             {"radius": 2.5, "inner": 0.45, "height": 1.0}, ("starfish",)),
    Template("cube", "a cube or box: a solid block with square sides", _cube,
             {"width": 3.0, "height": 3.0}, ("box", "block", "square block", "dice")),
    Template("plus", "a plus sign or cross: two straight bars crossing at right angles, lying flat", _plus,
             {"length": 5.0, "thickness": 1.0, "height": 1.0}, ("cross", "plus sign", "t cross")),
    Template("letter_l", "the letter L: an upright stroke with a foot to one side, lying flat", _letter_l,
             {"width": 3.0, "length": 4.0, "thickness": 1.0, "height": 1.0}, ("l", "letter l", "corner")),
    Template("letter_t", "the letter T: a bar across the top of a long stem, lying flat", _letter_t,
             {"width": 5.0, "length": 4.0, "thickness": 1.0, "height": 1.0}, ("t", "letter t")),
    Template("snake", "a snake: a long wavy curving line slithering on the table", _snake,
             {"length": 5.0, "thickness": 1.0, "height": 1.0, "curvature": 1.0}, ("worm", "wave", "zigzag")),
    Template("tower", "a tower: a very tall narrow upright spire on a small square base", _tower,
             {"width": 3.0, "radius": 0.6, "height": 5.0}, ("spire", "skyscraper", "lighthouse")),
    Template("wall", "a wall: a long straight upright slab, tall and thin", _wall,
             {"length": 5.0, "thickness": 1.0, "height": 3.0}, ("fence", "barrier")),
    Template("stairs", "stairs: a staircase of steps rising from one side to the other", _stairs,
             {"length": 4.0, "width": 3.0, "height": 4.0, "steps": 4.0}, ("staircase", "steps")),
    Template("heart", "a heart: two round lobes on top of a point, lying flat", _heart,
             {"radius": 1.6, "height": 1.0}, ("love heart",)),
    Template("bowl", "a bowl: a shallow open dish with low walls around a base", _bowl,
             {"radius": 2.6, "height": 2.0, "thickness": 0.9}, ("dish",)),
    Template("ball", "a ball or sphere: a round solid lump", _ball,
             {"radius": 1.5}, ("sphere", "orb", "lump", "dome")),
]}

# the wider library (objects, animals, letters, digits from ASCII maps); 'o' went from ring to letter_o
# and 'cup' from bowl to cup. Imported here, at the end, because the library builds on Template above.
from pipeline.prior.library import library_templates  # noqa: E402

TEMPLATES.update({t.name: t for t in library_templates()})
