"""The rater app and admin page under Streamlit's AppTest (no browser): flow, order, resume, security."""

from __future__ import annotations

from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

import survey_app
from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.ordering import item_order
from survey_app.storage import open_store

APP = str(Path(survey_app.__file__).with_name("app.py"))
ADMIN = "views/admin.py"


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey-app")
    trials = make_demo_trials(root / "trials", shapes=("X", "flower"), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=21, attention_checks=1))


def run_app(rater: str | None = None, secrets: dict | None = None) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=30)
    if rater:
        at.query_params["rater"] = rater
    for k, v in (secrets or {}).items():
        at.secrets[k] = v
    return at.run()


def page_text(at: AppTest) -> str:
    """Everything a rater can read on the current page."""
    parts = [e.value for kind in ("title", "markdown", "caption", "info", "success", "warning", "error")
             for e in getattr(at, kind)]
    for r in at.radio:
        parts += [r.label, *map(str, r.options)]
    parts += [b.label for b in at.button] + [c.label for c in at.checkbox]
    return "\n".join(str(p) for p in parts)


def current_item(at: AppTest) -> str:
    """The item on the page (widget keys are '<question>_<item id>')."""
    keys = {r.key.split("_", 1)[1] for r in at.radio}
    assert len(keys) == 1, keys
    return keys.pop()


def consent(at: AppTest) -> str:
    assert at.title[0].value == "Rating clay shapes"
    assert at.button[0].disabled  # no start before agreeing
    at.checkbox(key="consent").check().run()
    at.button[0].click().run()
    assert at.title[0].value == "Instructions"
    at.button[0].click().run()
    return at.query_params["rater"]


def answer(at: AppTest, bundle, prompt: int, quality: int) -> str:
    item = current_item(at)
    it = bundle.item(item)
    if it.kind == "attention":
        prompt = quality = it.expected
    at.radio[0].set_value(prompt)
    at.radio[1].set_value(quality)
    at.button[0].click().run()
    assert not at.exception, at.exception
    return item


def test_survey_app_rater_goes_from_consent_to_thanks(db, bundle):
    at = run_app()
    rater = consent(at)
    n = len(bundle.items)
    seen = []
    for k in range(n):
        assert at.progress[0].value == round(100 * k / n)
        text = page_text(at)
        it = bundle.item(current_item(at))
        assert f"How well does this shape match the prompt '{it.shape}'?" in text
        assert "What would you rate the quality of this shape?" in text
        assert at.radio[0].options == ["1 = not at all", "2", "3", "4", "5 = extremely"]
        assert at.radio[1].options == ["1 = poor", "2", "3", "4", "5 = excellent"]
        assert len(at.get("image")) == 1
        seen.append(answer(at, bundle, prompt=k % 5 + 1, quality=5 - k % 5))
    assert at.title[0].value == "Thank you!"
    store = open_store(db)
    assert seen == store.order(rater)
    rows = store.ratings_rows()
    assert len(rows) == 2 * n
    for k, item in enumerate(seen):
        it = bundle.item(item)
        got = {r["question"]: r["rating"] for r in rows if r["item_id"] == item}
        want = {"prompt": it.expected, "quality": it.expected} if it.kind == "attention" else \
            {"prompt": k % 5 + 1, "quality": 5 - k % 5}
        assert got == want
    assert store.rater_progress()[0]["finished_at"] is not None
    assert store.rater_progress()[0]["attention_passed"] is True


def test_survey_app_needs_both_answers_before_next(db, bundle):
    at = run_app()
    rater = consent(at)
    first = current_item(at)
    at.radio[0].set_value(4)
    at.button[0].click().run()
    assert "Please answer both questions" in at.warning[0].value
    assert current_item(at) == first
    assert open_store(db).ratings_rows() == []  # nothing stored from half an answer
    at.radio[1].set_value(6)
    with pytest.raises(ValueError):  # the scale offers 1..5 only: 6 cannot even be sent
        at.button[0].click().run()
    assert open_store(db).ratings_rows() == []
    at.radio[1].set_value(2)
    at.button[0].click().run()
    assert current_item(at) != first
    assert len(open_store(db).ratings_rows()) == 2 and open_store(db).order(rater)[0] == first


def test_survey_app_order_differs_between_raters_and_is_reproducible(db, bundle, monkeypatch):
    # fixed rater ids: two random ones give the same order of 5 items once in 120 runs
    import survey_app.storage as storage

    ids = iter(["rater-order-a", "rater-order-b"])
    monkeypatch.setattr(storage.secrets, "token_urlsafe", lambda n=None: next(ids))
    orders = {}
    for _ in range(2):
        at = run_app()
        rater = consent(at)
        seen = [answer(at, bundle, 3, 3) for _ in bundle.items]
        orders[rater] = seen
    assert set(orders) == {"rater-order-a", "rater-order-b"}
    (a, seq_a), (b, seq_b) = orders.items()
    assert seq_a != seq_b and sorted(seq_a) == sorted(seq_b) == sorted(it.id for it in bundle.items)
    ids = [it.id for it in bundle.items]
    checks = {it.id for it in bundle.items if it.kind == "attention"}
    assert seq_a == item_order(ids, bundle.seed, a, attention=checks)
    assert seq_b == item_order(ids, bundle.seed, b, attention=checks)
    assert seq_a[0] not in checks and seq_b[0] not in checks  # a shape item comes first


def test_survey_app_resumes_after_restart(db, bundle):
    at = run_app()
    rater = consent(at)
    done = [answer(at, bundle, 2, 4) for _ in range(2)]
    st.cache_resource.clear()  # a restarted server: a fresh store and bundle
    again = run_app(rater=rater)
    order = open_store(db).order(rater)
    assert done == order[:2]
    assert current_item(again) == order[2]  # no consent, no instructions: straight to the next item
    assert at.progress[0].value == again.progress[0].value
    assert again.radio[0].value is None and again.radio[1].value is None
    rest = [answer(again, bundle, 5, 1) for _ in order[2:]]
    assert done + rest == order and again.title[0].value == "Thank you!"
    assert run_app(rater=rater).title[0].value == "Thank you!"  # a finished link stays finished
    assert len(open_store(db).ratings_rows()) == 2 * len(order)


def test_survey_app_pages_show_no_source_and_no_other_rater(db, bundle):
    first = run_app()
    rater_a = consent(first)
    for _ in bundle.items:
        answer(first, bundle, 1, 1)
    at = run_app()
    texts = [page_text(at)]
    rater_b = consent(at)
    for _ in bundle.items:
        texts.append(page_text(at))
        assert at.radio[0].value is None and at.radio[1].value is None  # nothing pre-filled
        answer(at, bundle, 5, 5)
    texts.append(page_text(at))
    hidden = [rater_a, "pipeline", "oracle", "attention-check", str(bundle.root)]
    hidden += [it.trial for it in bundle.items if it.trial] + [it.id for it in bundle.items]
    for text in texts:
        for word in hidden:
            assert word not in text, f"{word!r} shown to rater {rater_b}"
    # a made-up or someone else's half-typed link starts nothing and shows nothing
    bogus = run_app(rater=rater_a[:-1] + ("x" if rater_a[-1] != "x" else "y"))
    assert "not valid" in bogus.error[0].value and not bogus.radio
    assert len(open_store(db).rater_progress()) == 2


def test_survey_admin_absent_without_password(db):
    at = run_app()
    with pytest.raises(ValueError, match="navigation page"):
        at.switch_page(ADMIN)


def test_survey_admin_refuses_wrong_password(db, bundle, monkeypatch):
    rater = consent(run_app())
    monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", "correct horse battery")
    at = run_app()
    at.switch_page(ADMIN).run()
    assert at.title[0].value == "Survey admin" and not at.dataframe
    at.text_input[0].input("correct horse")
    at.button[0].click().run()
    assert at.error[0].value == "Wrong password." and not at.dataframe and not at.metric
    at.text_input[0].input("correct horse battery")
    at.button[0].click().run()
    assert not at.error and len(at.dataframe) == 2
    raters = at.dataframe[0].value
    assert list(raters["rater_id"]) == [rater] and int(raters["assigned"][0]) == len(bundle.items)
    assert "rating" not in raters.columns and "rating" not in at.dataframe[1].value.columns


def test_survey_admin_password_from_secrets(db):
    at = run_app(secrets={"survey_admin_password": "s3cret"})
    at.switch_page(ADMIN).run()
    at.text_input[0].input("s3cret")
    at.button[0].click().run()
    assert at.metric and at.metric[0].label == "Raters started"
