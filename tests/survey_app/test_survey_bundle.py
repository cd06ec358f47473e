"""The survey item bundle: opaque ids and image names, validation, the seeded rater order."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from pipeline.common.errors import InputError
from survey_app.bundle import BuildConfig, build_bundle, load_bundle
from survey_app.demo import make_demo_trial, make_demo_trials
from survey_app.ordering import item_order

SHAPES = ("X", "flower")
SOURCES = ("pipeline", "oracle")


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    return make_demo_trials(tmp_path_factory.mktemp("trials"), shapes=SHAPES, sources=SOURCES, seed=0)


def test_survey_bundle_ids_and_image_names_reveal_nothing(trials, tmp_path):
    b = build_bundle(trials, tmp_path / "b", BuildConfig(seed=5, attention_checks=1))
    shape_items = [it for it in b.items if it.kind == "shape"]
    assert len(shape_items) == len(trials) and len(b.items) == len(trials) + 1
    assert {it.source for it in shape_items} == set(SOURCES)
    forbidden = [s.lower() for s in SHAPES + SOURCES] + ["attention", "t0", "trial"]
    for it in b.items:
        assert len(it.id) == 12 and all(c in "0123456789abcdef" for c in it.id)
        assert it.image == f"{it.id}.png"
        assert not any(word in it.id.lower() for word in forbidden if len(word) > 1)
        png = (b.root / "images" / it.image).read_bytes()
        for text in (it.source, it.trial, it.shape):
            if text and len(text) > 1:
                assert text.encode() not in png, f"{text!r} leaks into the image file"
        with Image.open(b.root / "images" / it.image) as im:
            assert im.size == (512, 512)
            assert not {k for k in im.info if k not in ("dpi", "gamma", "srgb")}, im.info
    files = sorted(p.name for p in (b.root / "images").iterdir())
    assert files == sorted(it.image for it in b.items)
    # the manifest, kept server-side, holds the mapping and the build config
    m = json.loads((b.root / "manifest.json").read_text())
    assert m["config"] == {"camera": "iso", "px": 512, "seed": 5, "attention_checks": 1, "platform": "none",
                           "completion_code": None, "completion_url": None, "failed_check_code": None,
                           "items_per_rater": None, "assignment_timeout_s": 3600.0}
    assert {i["trial"] for i in m["items"] if i["kind"] == "shape"} == {str(t.resolve()) for t in trials}


def test_survey_bundle_is_reproducible_per_seed(trials, tmp_path):
    a = build_bundle(trials, tmp_path / "a", BuildConfig(seed=1))
    b = build_bundle(trials, tmp_path / "b", BuildConfig(seed=1))
    c = build_bundle(trials, tmp_path / "c", BuildConfig(seed=2))
    key = lambda bundle: sorted((it.id, it.trial) for it in bundle.items)  # noqa: E731
    assert key(a) == key(b)
    assert {it.id for it in a.items}.isdisjoint({it.id for it in c.items})
    loaded = load_bundle(tmp_path / "a")
    assert [it.id for it in loaded.items] == [it.id for it in a.items] and loaded.seed == 1


def test_survey_bundle_refuses_trial_without_rater_image(trials, tmp_path):
    small = make_demo_trial(tmp_path / "small", "line", px=(224,))
    with pytest.raises(InputError, match=r"small.*512 px rater image"):
        build_bundle([*trials, small], tmp_path / "out")
    assert not (tmp_path / "out").exists()  # nothing half-written
    assert not list(tmp_path.glob(".out.partial-*"))
    with pytest.raises(InputError, match="given twice"):
        build_bundle([trials[0], trials[0]], tmp_path / "out2")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("data")
    with pytest.raises(InputError, match="not empty"):
        build_bundle(trials, tmp_path / "full")
    assert (tmp_path / "full" / "keep.txt").read_text() == "data"
    with pytest.raises(InputError, match="no manifest"):
        load_bundle(tmp_path / "full")


def test_survey_order_is_seeded_per_rater():
    ids = [f"{i:012x}" for i in range(12)]
    a1, a2 = item_order(ids, 3, "rater-a"), item_order(list(reversed(ids)), 3, "rater-a")
    assert a1 == a2 and sorted(a1) == ids  # depends on the set of items, not their order
    b = item_order(ids, 3, "rater-b")
    assert b != a1 and sorted(b) == ids
    assert item_order(ids, 4, "rater-a") != a1
    orders = {tuple(item_order(ids, 0, f"r{i:03d}")) for i in range(25)}
    assert len(orders) == 25


def test_survey_bundle_old_manifest_without_platform_fields_loads(trials, tmp_path):
    b = build_bundle(trials, tmp_path / "old", BuildConfig(seed=2))
    path = b.root / "manifest.json"
    m = json.loads(path.read_text())
    m["config"] = {"camera": "iso", "px": 512, "seed": 2, "attention_checks": 0}  # as written before issue 19
    path.write_text(json.dumps(m))
    cfg = load_bundle(b.root).config
    assert (cfg.platform, cfg.completion_code, cfg.items_per_rater, cfg.assignment_timeout_s) == \
        ("none", None, None, 3600.0)


def test_survey_bundle_refuses_a_tampered_platform_config(trials, tmp_path):
    b = build_bundle(trials, tmp_path / "t", BuildConfig(seed=2))
    path = b.root / "manifest.json"
    m = json.loads(path.read_text())
    m["config"].update(platform="prolific", completion_code="<script>")
    path.write_text(json.dumps(m))
    with pytest.raises(InputError, match="manifest.json.*completion-code"):
        load_bundle(b.root)
    m["config"].update(completion_code="OK", items_per_rater=len(trials) + 1)
    path.write_text(json.dumps(m))
    with pytest.raises(InputError, match="items-per-rater"):
        load_bundle(b.root)
