"""Faults found by trying the survey as raters and as an attacker (issue 19), each pinned by a test.

Tampered radio values, a blank admin password, the admin page's layout and its CSV download, the
phone-width layout of the two scales, and the browser-session id passed with each showing.
`serve`'s bad inputs (database, port, password) are in test_survey_cli.py.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import streamlit as st
from streamlit.proto.WidgetStates_pb2 import WidgetState
from streamlit.testing.v1 import AppTest
from streamlit.testing.v1 import element_tree

import survey_app
from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import SurveyStore, open_store

APP = str(Path(survey_app.__file__).with_name("app.py"))
ADMIN = "views/admin.py"
REAL_WIDGET_STATE = element_tree.Radio._widget_state


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey-faults")
    trials = make_demo_trials(root / "trials", shapes=("X", "flower"), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=8))


def started(secrets: dict | None = None) -> AppTest:
    """An AppTest past consent and instructions, on the first item."""
    at = AppTest.from_file(APP, default_timeout=30)
    for k, v in (secrets or {}).items():
        at.secrets[k] = v
    at.run()
    at.checkbox(key="consent").check().run()
    at.button[0].click().run()
    at.button[0].click().run()
    assert len(at.radio) == 2, "not on an item page"
    return at


def forge(monkeypatch, question: str, fill) -> None:
    """Make the test browser send a forged widget state for ``question``'s radio (what a tampered
    websocket message carries): ``fill(ws)`` sets the value field."""
    real = REAL_WIDGET_STATE

    def forged(self):
        if not self.key.startswith(question + "_"):
            return real.fget(self)
        ws = WidgetState()
        ws.id = self.id
        fill(ws)
        return ws

    monkeypatch.setattr(element_tree.Radio, "_widget_state", property(forged))


def _int9(ws):
    ws.int_value = 9


def _double(ws):
    ws.double_value = 2.5


def _str9(ws):
    ws.string_value = "9"


def _strlabel(ws):
    ws.string_value = "5 = excellent"  # the other question's label


@pytest.mark.parametrize("fill", [_int9, _double, _str9, _strlabel], ids=["int 9", "double", "string 9", "label"])
def test_survey_tampered_radio_value_is_refused_without_traceback(db, monkeypatch, fill):
    at = started()
    first = at.radio[0].key.split("_")[1]
    forge(monkeypatch, "prompt", fill)
    at.radio[1].set_value(3)
    at.radio[0].set_value(2)  # what the test browser would have sent; the forged state replaces it
    at.button[0].click().run()
    assert not at.exception, at.exception[0].message
    shown = " ".join(w.value for w in [*at.warning, *at.error])
    assert "please choose a value from 1 to 5" in shown.lower()
    assert open_store(db).ratings_rows() == []
    # the page still works: the same item, fresh radios, a real answer is taken
    monkeypatch.setattr(element_tree.Radio, "_widget_state", REAL_WIDGET_STATE)
    assert len(at.radio) == 2 and {r.key.split("_")[1] for r in at.radio} == {first}
    assert at.radio[0].value is None
    at.radio[0].set_value(4)
    at.radio[1].set_value(1)
    at.button[0].click().run()
    assert not at.exception
    rows = open_store(db).ratings_rows()
    assert {(r["item_id"], r["question"], r["rating"]) for r in rows} == {(first, "prompt", 4), (first, "quality", 1)}


def test_survey_blank_admin_password_is_no_password(db, monkeypatch):
    for blank in (" ", "   ", "\t\n", ""):
        monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", blank)
        at = AppTest.from_file(APP, default_timeout=30).run()
        with pytest.raises(ValueError, match="navigation page"):
            at.switch_page(ADMIN)
    monkeypatch.delenv("SURVEY_ADMIN_PASSWORD")
    at = AppTest.from_file(APP, default_timeout=30)
    at.secrets["survey_admin_password"] = "  "
    at.run()
    with pytest.raises(ValueError, match="navigation page"):
        at.switch_page(ADMIN)


def test_survey_blank_admin_password_settings(monkeypatch):
    from survey_app.settings import admin_password, blank_admin_password

    monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", " ")
    assert admin_password() is None and blank_admin_password() == "SURVEY_ADMIN_PASSWORD"
    monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", " pass word ")
    assert admin_password() == " pass word " and blank_admin_password() is None
    monkeypatch.delenv("SURVEY_ADMIN_PASSWORD")
    assert admin_password() is None and blank_admin_password() is None


def _login(monkeypatch) -> AppTest:
    monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", "correct horse battery")
    at = AppTest.from_file(APP, default_timeout=30).run()
    at.switch_page(ADMIN).run()
    at.text_input[0].input("correct horse battery")
    at.button[0].click().run()
    assert not at.exception and at.metric
    return at


def test_survey_admin_page_offers_no_download(db, monkeypatch):
    store = open_store(db)
    started()  # one rater with an answer, so there is something a download would carry
    rater = store.rater_progress()[0]["rater_id"]
    store.answer_item(rater, store.order(rater)[0], {"prompt": 3, "quality": 3})
    at = _login(monkeypatch)
    assert not at.get("download_button")
    assert any("sculpt survey export" in c.value and "--db" in c.value for c in at.code)


def test_survey_admin_page_is_wide_and_rater_page_is_not(db, monkeypatch):
    calls: list[dict] = []
    real = st.set_page_config

    def spy(*args, **kw):
        calls.append(kw)
        return real(*args, **kw)

    monkeypatch.setattr(st, "set_page_config", spy)
    started()
    # one layout per run: a second one in the same run is not applied in the browser (Streamlit 1.68)
    assert {c["layout"] for c in calls if c.get("layout")} == {"centered"}
    at = _login(monkeypatch)
    calls.clear()
    at.run()  # a run of the admin page
    assert at.metric and {c["layout"] for c in calls if c.get("layout")} == {"wide"}


def test_survey_both_scales_share_one_grid(db):
    """The two radio groups lay out the same at any width: a 5-column grid, each group the full width.
    (The browser check at 375 px is in test_survey_browser.py.)"""
    from survey_app.rater_view import CSS, RADIO_GRID_SELECTOR

    assert RADIO_GRID_SELECTOR in CSS and "grid-template-columns: repeat(5, minmax(0, 1fr))" in CSS
    at = started()
    assert [r.proto.horizontal for r in at.radio] == [True, True]
    assert all(r.key.startswith(q) for r, q in zip(at.radio, ("prompt", "quality")))


def test_survey_item_showing_passes_the_browser_session(db, monkeypatch):
    seen: list[tuple] = []
    real = SurveyStore.mark_shown

    def spy(self, rater_id, item_id, **kw):
        seen.append((rater_id, item_id, kw.get("visit")))
        try:
            return real(self, rater_id, item_id, **kw)
        except TypeError:  # a storage without visits yet
            return real(self, rater_id, item_id)

    monkeypatch.setattr(SurveyStore, "mark_shown", spy)
    at = started()
    rater = at.query_params["rater"]
    at.radio[0].set_value(3)
    at.radio[1].set_value(3)
    at.button[0].click().run()
    assert len(seen) == 2 and all(v for _, _, v in seen)
    assert seen[0][2] == seen[1][2]  # one browser session, one visit
    st.cache_resource.clear()
    again = AppTest.from_file(APP, default_timeout=30)
    again.query_params["rater"] = rater
    again.run()  # a resume in a new browser session: a new visit
    assert len(seen) == 3 and seen[2][2] not in (None, seen[0][2])
