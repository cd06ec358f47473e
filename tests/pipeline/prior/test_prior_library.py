"""The wider template library (pipeline.prior.library): every template stands under the gravity rule,
maps redraw exactly at their defaults, modifiers scale them, glyphs are one piece, aliases are clean."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from pipeline.planner.grid import gravity_valid
from pipeline.prior.base import PriorResult
from pipeline.prior.library import DIGITS, LETTERS, OBJECTS, heightmap, parse_map, relief
from pipeline.prior.modifiers import MODIFIERS, apply_modifiers, words
from pipeline.prior.shapes import TEMPLATES
from pipeline.prior.templates import FILLER, TemplatePrior, draw
from pipeline.world.base import CELL_SIZE

MAPS = {name: rows for _, name, _, _, rows in OBJECTS}
MAPS.update({f"letter_{ch}": rows for ch, rows in LETTERS})
MAPS.update({f"digit_{d}": rows for d, _, rows in DIGITS})
GLYPHS = [f"letter_{c}" for c in "abcdefghijklmnopqrstuvwxyz" if c not in "xlt"] + [f"digit_{d}" for d in range(10)]
REQUIRED = ("house tree car boat cat dog mushroom bridge arch table bed cup moon sun fish bird duck turtle "
            "rabbit apple cake castle rocket mountain tent sofa bench bottle candle crown key arrow snowman "
            "umbrella cloud hat").split()
OLD = ["x", "line", "flower", "column", "pyramid", "airplane", "chair", "pottery", "ring", "triangle", "star",
       "cube", "plus", "letter_l", "letter_t", "snake", "tower", "wall", "stairs", "heart", "bowl", "ball"]
EIGHT = np.ones((3, 3), dtype=bool)


def _occ(name: str, mods: list[str] = ()) -> np.ndarray:
    t = TEMPLATES[name]
    return draw(t, apply_modifiers(t.defaults, list(mods), t.limits))[1]


def _layers(occ: np.ndarray) -> int:
    ks = np.flatnonzero(occ.any(axis=(0, 1)))
    return int(ks[-1] + 1) if len(ks) else 0


def _x_extent(occ: np.ndarray) -> int:
    i = np.flatnonzero(occ.any(axis=(1, 2)))
    return int(i[-1] - i[0] + 1)


def _keys(name: str) -> set[str]:
    t = TEMPLATES[name]
    return {" ".join(words(a)) for a in (t.name, t.name.replace("_", " "), *t.aliases)}


def test_the_library_holds_the_objects_and_the_glyphs():
    assert set(OLD) <= set(TEMPLATES) and set(REQUIRED) <= set(TEMPLATES) and set(GLYPHS) <= set(TEMPLATES)
    new_objects = [n for n in MAPS if n not in GLYPHS]
    assert len(new_objects) >= 32 and not set(new_objects) & set(OLD)
    assert set(MAPS) == set(TEMPLATES) - set(OLD)
    assert {"letter_x", "digit_x"}.isdisjoint(TEMPLATES)


@pytest.mark.parametrize("name", sorted(TEMPLATES))
@pytest.mark.parametrize("mods", [[], ["tall"], ["long"], ["tiny"]], ids=str)
def test_every_template_stacks_bottom_up_under_gravity(name, mods):
    cloud, occ = draw(TEMPLATES[name], apply_modifiers(TEMPLATES[name].defaults, mods, TEMPLATES[name].limits))
    cells = PriorResult(cloud=cloud, occupancy=occ, name=name).cells()
    assert cells and gravity_valid(cells)


@pytest.mark.parametrize("name", sorted(MAPS))
def test_maps_redraw_exactly_at_their_defaults(name):
    t = TEMPLATES[name]
    cloud, occ = draw(t, t.defaults)
    H = parse_map(MAPS[name])
    assert occ.shape == (5, 5, 5) and occ.sum() >= 3
    assert np.array_equal(occ, H[:, :, None] > np.arange(5)[None, None, :])  # the map, as a height field
    half = 2.5 * CELL_SIZE + 1e-6
    assert np.all(np.abs(cloud[:, :2]) <= half) and 0 <= cloud[:, 2].min() and cloud[:, 2].max() <= 5 * CELL_SIZE


@pytest.mark.parametrize("name", sorted(MAPS))
def test_tall_makes_it_taller_and_long_longer(name):
    base = _occ(name)
    assert _layers(_occ(name, ["tall"])) > _layers(base) or _layers(_occ(name, ["tall"])) == 5
    assert _x_extent(_occ(name, ["long"])) > _x_extent(base) or _x_extent(base) == 5
    assert _layers(_occ(name, ["flat"])) == 1


def test_scaling_resamples_the_map_about_the_centre():
    t = TEMPLATES["house"]  # 4 x 3, walls 2, ridge 3
    big = draw(t, {**t.defaults, "length": 5.0, "width": 5.0, "height": 5.0})[1]
    assert big.any(axis=2).all() or big.any(axis=2).sum() >= 20
    assert _layers(big) == 5 and big[:, 2, 4].sum() >= 3 and not big[:, 0, 4].any()  # the ridge stays on top


@pytest.mark.parametrize("name", GLYPHS)
def test_glyphs_are_one_flat_piece(name):
    occ = _occ(name)
    assert _layers(occ) == 1 and occ.sum() >= 5
    assert ndimage.label(occ[:, :, 0], structure=EIGHT)[1] == 1
    assert "lying flat" in TEMPLATES[name].description


def test_glyphs_differ_from_each_other_and_from_the_letter_templates():
    pics = {n: _occ(n).tobytes() for n in GLYPHS + ["x", "letter_l", "letter_t", "ring"]}
    assert len(set(pics.values())) == len(pics)


def test_no_alias_belongs_to_two_templates():
    seen: dict[str, str] = {}
    for name in TEMPLATES:
        for key in _keys(name):
            assert key not in seen, f"'{key}' is both {seen.get(key)} and {name}"
            seen[key] = name
    assert "cup" not in TEMPLATES["bowl"].aliases and "o" not in TEMPLATES["ring"].aliases
    assert not {"x", "l", "t"} & {a for n in GLYPHS for a in TEMPLATES[n].aliases}


def test_new_aliases_hold_no_modifier_word_and_each_names_its_template(monkeypatch):
    from pipeline.prior import embedding

    monkeypatch.setattr(embedding, "load_model", lambda: (_ for _ in ()).throw(AssertionError("model loaded")))
    prior = TemplatePrior()
    for name in MAPS:
        t = TEMPLATES[name]
        assert t.description and t.aliases, name
        for a in t.aliases:
            bad = set(words(a)) & set(MODIFIERS)
            assert not bad and words(a), f"{name}: alias '{a}' holds {bad}"
            assert prior.match(f"a {a}") == (name, 1.0), a  # 'a stick figure' is a person, not a stick


def test_a_filler_word_inside_an_alias_does_not_make_another_template():
    assert "figure" in FILLER and TemplatePrior().match("a stick figure") == ("person", 1.0)
    assert TemplatePrior().match("a stick") == ("line", 1.0)


def test_everyday_names_match_exactly_without_the_model(monkeypatch):
    from pipeline.prior import embedding

    monkeypatch.setattr(embedding, "load_model", lambda: (_ for _ in ()).throw(AssertionError("model loaded")))
    prior = TemplatePrior()
    for prompt, name in [("a coffee mug", "cup"), ("a puppy", "dog"), ("a bunny", "rabbit"), ("a pine tree", "tree"),
                         ("a sailboat", "boat"), ("a crescent moon", "moon"), ("the number 7", "digit_7"),
                         ("number seven", "digit_7"), ("the letter A", "letter_a"), ("letter B", "letter_b"),
                         ("o", "letter_o"), ("a tall house", "house"), ("a couch", "sofa"), ("a cup", "cup"),
                         ("a capital letter B made of clay", "letter_b"), ("the digit 3 in clay", "digit_3")]:
        assert prior.match(prompt) == (name, 1.0), prompt


def test_builders_reject_bad_maps():
    with pytest.raises(ValueError):
        parse_map("###\n###")
    with pytest.raises(ValueError):
        parse_map("\n".join(["....."] * 5))
    with pytest.raises(ValueError):  # a 3-wide drawing must sit in columns 1-3, where span centres it
        heightmap("off", "misplaced", "111..\n111..\n111..\n.....\n.....")
    with pytest.raises(ValueError):
        relief("digits", "not a bitmap", ".....\n.121.\n.....\n.....\n.....")


def test_the_library_imports_on_its_own():
    code = "import pipeline.prior.library as l; from pipeline.prior.shapes import TEMPLATES; assert 'house' in TEMPLATES"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
