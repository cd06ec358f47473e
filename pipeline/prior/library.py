"""The wider template library: objects, animals, letters and digits drawn from 5 x 5 ASCII maps.

Two generic builders make a Template from a map seen from above, row 0 the far side (+y), column 0
at -x:

* ``heightmap``: digits 0-5 ('.' = 0) are column heights, a height field by construction;
* ``relief``: '#' cells are one layer high (letters, digits, and side views of shapes that overhang,
  drawn lying flat).

Both take the parameters length (x extent, cells), width (y extent) and height (tallest column) and
resample the map continuously, centred as ``shapes.span`` centres an extent; with the default
parameters the drawn occupancy is the map itself. Every column is filled from the table up, so each
template stands under the planner's gravity rule.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:  # shapes imports this module at its end; the runtime imports are in the functions
    from .shapes import Template

N = 5  # map side, cells


def parse_map(text: str) -> np.ndarray:
    """A 5-line map ('.' = 0, '#' = 1, digits = heights) as a (5, 5) int array indexed [i, j] (x, y)."""
    rows = [r.strip() for r in text.strip().splitlines()]
    if len(rows) != N or any(len(r) != N for r in rows):
        raise ValueError(f"a map is {N} lines of {N} characters, got {rows}")
    grid = np.array([[0 if ch == "." else 1 if ch == "#" else int(ch) for ch in r] for r in rows])
    if grid.max() < 1 or grid.max() > N:
        raise ValueError(f"map heights must be in 0..{N} with at least one filled cell: {rows}")
    return grid[::-1].T.copy()  # row 0 is the far side: j = 4 - row, i = column


def _extent(filled: np.ndarray) -> tuple[int, int]:
    """First index and count of the filled indices of a boolean axis profile."""
    idx = np.flatnonzero(filled)
    return int(idx[0]), int(idx[-1] - idx[0] + 1)


def _check_placed(H: np.ndarray) -> None:
    """The map's used box must sit where ``span`` puts an extent of its size (so defaults redraw it)."""
    from .shapes import span

    for axis, (lo, n) in (("x", _extent(H.any(axis=1))), ("y", _extent(H.any(axis=0)))):
        if abs(span(n)[0] - lo) > 1e-9:
            raise ValueError(f"a map {n} cells wide in {axis} must start at {span(n)[0]:g}, not {lo}")


def map_defaults(H: np.ndarray) -> dict:
    """The parameters that redraw map ``H`` as drawn: its used length, width and tallest column."""
    return {"length": float(_extent(H.any(axis=1))[1]), "width": float(_extent(H.any(axis=0))[1]),
            "height": float(H.max())}


def draw_map(H: np.ndarray, L, p: dict) -> np.ndarray:
    """The mask of map ``H`` scaled to ``p`` (length, width, height) on lattice ``L`` (X, Y, Z)."""
    from .shapes import span

    (i0, ni), (j0, nj) = _extent(H.any(axis=1)), _extent(H.any(axis=0))
    x0, x1 = span(p["length"])
    y0, y1 = span(p["width"])
    u = i0 + (np.asarray(L.X) - x0) / (x1 - x0) * ni  # map coordinates of each point
    v = j0 + (np.asarray(L.Y) - y0) / (y1 - y0) * nj
    inside = (u >= i0) & (u < i0 + ni) & (v >= j0) & (v < j0 + nj)
    iu = np.clip(np.floor(u).astype(int), i0, i0 + ni - 1)
    iv = np.clip(np.floor(v).astype(int), j0, j0 + nj - 1)
    top = np.where(inside, H[iu, iv], 0) * (p["height"] / H.max())
    Z = np.asarray(L.Z)
    return inside & (top > 0) & (Z >= 0) & (Z <= top)


def _builder(H: np.ndarray) -> Callable:
    def build(L, p: dict) -> np.ndarray:
        return draw_map(H, L, p)

    return build


def heightmap(name: str, description: str, text: str, aliases: tuple[str, ...] = ()) -> "Template":
    """A template from a map of column heights (digits 0-5, '.' = 0)."""
    from .shapes import Template

    H = parse_map(text)
    _check_placed(H)
    return Template(name, description, _builder(H), map_defaults(H), tuple(aliases))


def relief(name: str, description: str, text: str, aliases: tuple[str, ...] = ()) -> "Template":
    """A template from a one-layer bitmap ('#' filled, '.' empty), lying flat."""
    if set(text) - set("#.\n\t "):
        raise ValueError(f"a relief map holds only '#' and '.': {name}")
    t = heightmap(name, description, text, aliases)
    # strokes one cell wide vanish when a drawing is squeezed below its own size on a 5-cell grid, so a
    # relief shrinks no further than drawn ('a small letter O' is the letter O); it may grow and extrude
    lo_x, lo_y = t.defaults["length"], t.defaults["width"]
    t.limits.update({"length": (lo_x, float(N)), "width": (lo_y, float(N)), "height": (1.0, float(N))})
    return t


# --- the 5 x 5 font (A-Z less L, T, X, which have their own templates; 0-9) -----------------------

LETTERS: tuple[tuple[str, str], ...] = (
    ("a", """.###.
             #...#
             #####
             #...#
             #...#"""),
    ("b", """####.
             #...#
             ####.
             #...#
             ####."""),
    ("c", """.####
             #....
             #....
             #....
             .####"""),
    ("d", """####.
             #...#
             #...#
             #...#
             ####."""),
    ("e", """#####
             #....
             ####.
             #....
             #####"""),
    ("f", """#####
             #....
             ####.
             #....
             #...."""),
    ("g", """.####
             #....
             #..##
             #...#
             .###."""),
    ("h", """#...#
             #...#
             #####
             #...#
             #...#"""),
    ("i", """#####
             ..#..
             ..#..
             ..#..
             #####"""),
    ("j", """..###
             ...#.
             ...#.
             #..#.
             .##.."""),
    ("k", """#...#
             #..#.
             ###..
             #..#.
             #...#"""),
    ("m", """#...#
             ##.##
             #.#.#
             #...#
             #...#"""),
    ("n", """#...#
             ##..#
             #.#.#
             #..##
             #...#"""),
    ("o", """.###.
             #...#
             #...#
             #...#
             .###."""),
    ("p", """####.
             #...#
             ####.
             #....
             #...."""),
    ("q", """.###.
             #...#
             #.#.#
             #..#.
             .##.#"""),
    ("r", """####.
             #...#
             ####.
             #..#.
             #...#"""),
    ("s", """.####
             #....
             .###.
             ....#
             ####."""),
    ("u", """#...#
             #...#
             #...#
             #...#
             .###."""),
    ("v", """#...#
             #...#
             #...#
             .#.#.
             ..#.."""),
    ("w", """#...#
             #...#
             #.#.#
             ##.##
             #...#"""),
    ("y", """#...#
             .#.#.
             ..#..
             ..#..
             ..#.."""),
    ("z", """#####
             ...#.
             ..#..
             .#...
             #####"""),
)

DIGITS: tuple[tuple[str, str, str], ...] = (
    ("0", "zero", """.###.
                     #..##
                     #.#.#
                     ##..#
                     .###."""),
    ("1", "", """..#..
                 .##..
                 ..#..
                 ..#..
                 .###."""),  # 'one' is a filler word: no spelled-out alias
    ("2", "two", """.###.
                    #...#
                    ..##.
                    .#...
                    #####"""),
    ("3", "three", """####.
                      ....#
                      .###.
                      ....#
                      ####."""),
    ("4", "four", """#..#.
                     #..#.
                     #####
                     ...#.
                     ...#."""),
    ("5", "five", """#####
                     #....
                     ####.
                     ....#
                     ####."""),
    ("6", "six", """.###.
                    #....
                    ####.
                    #...#
                    .###."""),
    ("7", "seven", """#####
                      ....#
                      ...#.
                      ..#..
                      ..#.."""),
    ("8", "eight", """.###.
                      #...#
                      .###.
                      #...#
                      .###."""),
    ("9", "nine", """.###.
                     #...#
                     .####
                     ....#
                     .###."""),
)


def _letter_aliases(ch: str) -> tuple[str, ...]:
    if ch == "a":  # 'a' is a filler word, so 'the letter A' reaches the matcher as 'letter'
        return ("letter", "capital letter")
    return (f"letter {ch}", f"capital {ch}", ch)


def _digit_aliases(d: str, word: str) -> tuple[str, ...]:
    spelled = (word, f"number {word}") if word else ()
    return (f"number {d}", f"digit {d}", d, *spelled)


def glyph_templates() -> list["Template"]:
    """letter_a .. letter_z (less l, t, x) and digit_0 .. digit_9, as flat reliefs."""
    out = [relief(f"letter_{ch}", f"the letter {ch.upper()}, lying flat", rows, _letter_aliases(ch))
           for ch, rows in LETTERS]
    out += [relief(f"digit_{d}", f"the digit {d}, lying flat", rows, _digit_aliases(d, word))
            for d, word, rows in DIGITS]
    return out


# --- objects and animals ---------------------------------------------------------------------------
# (kind, name, description, aliases, map); kind "h" = heightmap (3-D), "r" = relief (side view, flat)

OBJECTS: tuple[tuple[str, str, str, tuple[str, ...], str], ...] = (
    ("h", "house", "a house: a box-shaped home with walls and a pointed, pitched roof ridge on top",
     ("home", "cottage", "hut", "cabin", "bungalow"), """
     .....
     2222.
     3333.
     2222.
     ....."""),
    ("h", "tree", "a tree: a pine or fir tree, a round stepped cone narrowing from a wide base to a tip",
     ("pine tree", "pine", "fir", "fir tree", "christmas tree", "evergreen", "spruce", "conifer"), """
     .111.
     12321
     13531
     12321
     .111."""),
    ("h", "car", "a car: a long low body on the road with a raised cabin in the middle",
     ("automobile", "auto", "sedan", "race car", "racecar"), """
     .....
     12211
     12211
     12211
     ....."""),
    ("h", "boat", "a boat: a pointed hull floating on water with a mast and sail in the middle",
     ("ship", "sailboat", "sail boat", "sailing boat", "yacht", "canoe", "dinghy"), """
     .....
     1111.
     12412
     1111.
     ....."""),
    ("r", "cat", "a cat seen from the side: pointed ears, a body on four legs and a tail held up",
     ("kitten", "kitty", "pussycat", "tomcat"), """
     #.#.#
     ###.#
     .####
     .#.#.
     .#.#."""),
    ("r", "dog", "a dog seen from the side: a head with a snout and floppy ear, a body on legs, a wagging tail",
     ("puppy", "doggy", "doggie", "hound", "pup"), """
     .#...
     ###.#
     .####
     .#..#
     .#..#"""),
    ("r", "mushroom", "a mushroom seen from the side: a round domed cap on a short stem",
     ("toadstool", "fungus"), """
     .....
     .###.
     #####
     ..#..
     ..#.."""),
    ("r", "bridge", "a bridge seen from the side: a flat deck spanning an arch between two supports",
     ("footbridge", "viaduct", "arch bridge"), """
     .....
     #####
     ##.##
     #...#
     #...#"""),
    ("r", "arch", "an arch seen from the front: a rounded curve on two upright piers, open beneath",
     ("archway", "gateway"), """
     .###.
     #...#
     #...#
     #...#
     #...#"""),
    ("r", "table", "a table seen from the side: a flat tabletop resting on two legs",
     ("desk", "dining table", "coffee table"), """
     .....
     #####
     #...#
     #...#
     ....."""),
    ("h", "bed", "a bed: a mattress with a pillow, a headboard at one end and a footboard at the other",
     ("cot", "crib", "bunk bed"), """
     .....
     31112
     32112
     31112
     ....."""),
    ("h", "cup", "a cup: a hollow round mug for drinking with a handle on one side",
     ("mug", "coffee mug", "teacup", "tea cup", "coffee cup"), """
     .....
     333..
     3.32.
     333..
     ....."""),
    ("r", "moon", "a crescent moon: a curved sickle-shaped sliver of the moon, lying flat",
     ("crescent", "crescent moon"), """
     .###.
     ##...
     #....
     ##...
     .###."""),
    ("r", "sun", "the sun: a round disc with rays shining out all around it, lying flat",
     ("sunshine", "sunburst"), """
     #.#.#
     .###.
     #####
     .###.
     #.#.#"""),
    ("h", "fish", "a fish: an oval body with a forked tail fin, swimming",
     ("goldfish", "trout", "minnow", "fishy"), """
     .....
     .11.1
     1221.
     .11.1
     ....."""),
    ("r", "bird", "a bird seen from the side: a small head with a beak, a round body, a tail and thin legs",
     ("sparrow", "robin", "songbird", "birdie", "pigeon", "parrot"), """
     .##..
     ###..
     .###.
     ..###
     ..#.."""),
    ("r", "duck", "a duck seen from the side: a head with a flat bill on a neck, floating body and tail",
     ("duckling", "rubber duck", "ducky", "mallard"), """
     .##..
     ###..
     .#..#
     .####
     ..##."""),
    ("h", "turtle", "a turtle: a domed shell with four legs, a head and a tail sticking out",
     ("tortoise", "terrapin"), """
     ..1..
     12221
     .232.
     12221
     ..1.."""),
    ("r", "rabbit", "a rabbit seen from the front: two long upright ears on a round head and body",
     ("bunny", "hare", "bunny rabbit"), """
     .#.#.
     .#.#.
     .###.
     #####
     .###."""),
    ("h", "apple", "an apple: a round fruit with a short stem on top",
     ("red apple", "green apple"), """
     .111.
     12221
     12321
     12221
     .111."""),
    ("h", "cake", "a cake: a round tiered birthday cake, a wide layer under a smaller one, a candle on top",
     ("birthday cake", "wedding cake", "layer cake", "gateau"), """
     .222.
     23332
     23432
     23332
     .222."""),
    ("h", "castle", "a castle: four walls around a courtyard with taller towers at the corners and a gate",
     ("fort", "fortress", "citadel", "stronghold"), """
     42224
     2...2
     2...2
     2...2
     42.24"""),
    ("h", "rocket", "a rocket: a very tall upright body with fins around its base, ready for launch",
     ("spaceship", "rocket ship", "rocketship", "space rocket", "missile"), """
     .....
     ..2..
     .252.
     ..2..
     ....."""),
    ("h", "mountain", "a mountain: a big lumpy rocky peak rising from wide slopes",
     ("peak", "hill", "mountain peak", "summit"), """
     .112.
     12331
     23541
     12321
     .11.."""),
    ("h", "tent", "a tent: a camping tent, a low ridge with two sloping sides",
     ("camping tent", "pup tent"), """
     .....
     .121.
     .121.
     .121.
     .121."""),
    ("h", "sofa", "a sofa: a long padded couch with a backrest and an armrest at each end",
     ("couch", "settee", "loveseat", "love seat", "divan"), """
     .....
     33333
     21112
     21112
     ....."""),
    ("h", "bench", "a bench: a long narrow park bench with a low backrest",
     ("park bench", "pew"), """
     .....
     .....
     22222
     11111
     ....."""),
    ("h", "bottle", "a bottle: a wide body with a narrower neck rising from its top",
     ("wine bottle", "water bottle", "flask"), """
     .....
     .333.
     .353.
     .333.
     ....."""),
    ("h", "candle", "a candle: a thin upright wax stick on a flat round dish",
     ("candlestick", "taper", "wax candle"), """
     .....
     .111.
     .151.
     .111.
     ....."""),
    ("h", "crown", "a crown: a round band with a ring of points sticking up all around",
     ("tiara", "diadem"), """
     .323.
     3...3
     2...2
     3...3
     .323."""),
    ("r", "key", "a key: a round bow with a hole, a straight shaft and a tooth at the end, lying flat",
     ("door key", "house key"), """
     .....
     ###..
     #.###
     ###.#
     ....."""),
    ("r", "arrow", "an arrow: a straight shaft with a pointed arrowhead at one end, lying flat",
     ("arrow sign", "pointer"), """
     ..#..
     ...#.
     #####
     ...#.
     ..#.."""),
    ("h", "snowman", "a snowman: a round snowball body with a tall head stacked on top",
     ("snow man",), """
     .....
     .121.
     .252.
     .121.
     ....."""),
    ("r", "umbrella", "an umbrella seen from the side: a domed canopy on a pole with a hooked handle",
     ("parasol", "brolly"), """
     .###.
     #####
     ..#..
     ..#..
     .##.."""),
    ("h", "cloud", "a cloud: a soft puffy lumpy blob floating in the sky",
     ("cumulus", "storm cloud", "rain cloud", "raincloud"), """
     .....
     .121.
     12221
     11111
     ....."""),
    ("h", "hat", "a hat: a top hat, a tall round crown on a flat brim",
     ("top hat", "tophat", "topper"), """
     .111.
     13331
     13331
     13331
     .111."""),
    # a few more
    ("h", "egg", "an egg: a smooth oval lump lying on its side",
     ("easter egg",), """
     .....
     .111.
     .121.
     .121.
     .111."""),
    ("r", "bone", "a bone: a straight shaft with two round knobs at each end, lying flat",
     ("dog bone",), """
     .....
     #...#
     .###.
     #...#
     ....."""),
    ("r", "ladder", "a ladder: two long rails joined by evenly spaced rungs, lying flat",
     ("stepladder",), """
     #...#
     #####
     #...#
     #####
     #...#"""),
    ("r", "person", "a person: a stick figure with a head, arms spread out, a body and two legs, lying flat",
     ("human", "man", "woman", "boy", "girl", "stick figure", "stickman"), """
     ..#..
     #####
     ..#..
     .#.#.
     #...#"""),
    ("r", "robot", "a robot: a square head on a boxy body with arms and two legs, lying flat",
     ("droid", "automaton", "cyborg"), """
     .###.
     #####
     .###.
     .#.#.
     .#.#."""),
    ("r", "sword", "a sword: a long straight blade with a crossguard and a hilt, lying flat",
     ("blade", "dagger", "saber", "sabre"), """
     ..#..
     ..#..
     ..#..
     .###.
     ..#.."""),
    ("r", "spoon", "a spoon: a rounded bowl on a long straight handle, lying flat",
     ("teaspoon", "tablespoon"), """
     .....
     ##...
     #####
     ##...
     ....."""),
)


def object_templates() -> list["Template"]:
    """The objects and animals of OBJECTS as templates."""
    make = {"h": heightmap, "r": relief}
    return [make[kind](name, desc, rows, aliases) for kind, name, desc, aliases, rows in OBJECTS]


def library_templates() -> list["Template"]:
    """Every template of this library: objects and animals, then the glyphs."""
    return object_templates() + glyph_templates()
