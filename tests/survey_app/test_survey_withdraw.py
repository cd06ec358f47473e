"""Withdrawal: a rater's answers removed on request and the removal recorded, nobody else's row changed."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

import survey_app
from pipeline.cli.main import main
from pipeline.common.errors import InputError
from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import WITHDRAWAL_COLUMNS, open_store
from survey_items import complete, make_items

APP = str(Path(survey_app.__file__).with_name("app.py"))


@pytest.fixture
def store(tmp_path):
    s = open_store(f"sqlite:///{tmp_path / 'w.sqlite'}", create=True)
    s.load_items(make_items(5, 1, shapes=("X",), expected=2), bundle_seed=3, bundle_config={"items_per_rater": 3})
    yield s
    s.dispose()


def rated(store, names: list[str]) -> list[str]:
    """Raters who answered everything (the last one only half of the items, unfinished)."""
    for n in names[:-1]:
        store.new_rater(n)
        complete(store, n)
    last = store.new_rater(names[-1])
    for item in store.order(last)[:2]:
        store.mark_shown(last, item)
        store.answer_item(last, item, {"prompt": 5, "quality": 1})
    return names


def test_survey_withdraw_removes_one_rater_and_nothing_else(store):
    rated(store, ["keep-aa", "gone-bb", "keep-cc", "keep-dd"])
    before = store.ratings_frame()
    design_before = store.design_frame()
    n_gone = int((before["rater_id"] == "gone-bb").sum())
    assert n_gone == 2 * 4  # 3 shape items and the attention check, two questions each
    assert store.withdraw("gone-bb", reason="asked by e-mail", by="test") == n_gone
    after = store.ratings_frame()
    expected = before[before["rater_id"] != "gone-bb"].reset_index(drop=True)
    pd.testing.assert_frame_equal(after, expected)  # every other row exactly as it was
    pd.testing.assert_frame_equal(store.design_frame(),
                                  design_before[design_before["rater_id"] != "gone-bb"].reset_index(drop=True))
    (w,) = store.withdrawals()
    assert list(w) == list(WITHDRAWAL_COLUMNS)
    assert (w["rater_id"], w["answers_removed"], w["reason"], w["by"]) == ("gone-bb", n_gone, "asked by e-mail", "test")
    info = store.rater_info("gone-bb")
    assert info["withdrawn_at"] == w["withdrawn_at"] and info["attention_passed"] is None
    assert store.is_withdrawn("gone-bb") and not store.is_withdrawn("keep-aa") and not store.is_withdrawn("nobody")
    assert not store.has_rater("gone-bb") and store.has_rater("keep-aa")  # the link stops working
    progress = {r["rater_id"]: r for r in store.rater_progress()}
    assert progress["gone-bb"]["withdrawn_at"] and progress["gone-bb"]["assigned"] == 0
    item = store.order("keep-dd")[0]
    with pytest.raises(InputError, match="already withdrew"):
        store.withdraw("gone-bb")
    with pytest.raises(InputError, match="unknown rater"):
        store.withdraw("never-here")
    with pytest.raises(InputError, match="unknown rater"):
        store.withdraw("bad id; drop table")
    with pytest.raises(InputError, match="withdrew"):
        store.answer_item("gone-bb", item, {"prompt": 3, "quality": 3})
    with pytest.raises(InputError, match="withdrew"):
        store.arrive("none", "gone-bb")
    with pytest.raises(InputError, match="reason"):
        store.withdraw("keep-aa", reason="  ")
    assert len(store.ratings_frame()) == len(after)


def test_survey_withdrawn_assignments_stop_counting(store):
    a = store.new_rater("first-a")
    store.withdraw(a)
    b = store.new_rater("second-b")  # A's items no longer count: B may get any, as if A never came
    c = store.new_rater("third-c")
    shape = [i for i in store.order(b) + store.order(c) if not i.startswith("a")]
    assert len(shape) == 6 and len(set(shape)) == 5  # 3 + 3 over 5 items: one item twice, none three times
    assert {r["rater_id"] for r in store.design_rows()} == {b, c}


def test_survey_cli_withdraw(store, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")  # rich wraps cells at the default 80 columns
    rated(store, ["cli-keep", "cli-gone"])
    assert main(["survey", "withdraw", "--db", store.url, "--rater", "cli-gone", "--reason", "consent revoked"]) == 0
    out = capsys.readouterr().out
    assert "cli-gone" in out and "4 answers" in out
    assert store.withdrawals()[0]["reason"] == "consent revoked"
    assert main(["survey", "withdraw", "--db", store.url, "--rater", "cli-gone"]) == 2
    err = capsys.readouterr().err
    assert "already withdrew" in err and len(err.strip().splitlines()) == 1
    assert main(["survey", "withdraw", "--db", store.url, "--rater", "nobody-x"]) == 2
    err = capsys.readouterr().err
    assert "unknown rater" in err and len(err.strip().splitlines()) == 1
    assert main(["survey", "status", "--db", store.url]) == 0
    text = capsys.readouterr().out
    assert "1 withdrawn" in text and "Withdrawals" in text and "consent revoked" in text


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey-withdraw")
    trials = make_demo_trials(root / "trials", shapes=("X",), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=2))


def test_survey_admin_page_withdraws_a_rater(bundle, tmp_path, monkeypatch):
    db = f"sqlite:///{tmp_path / 'admin.sqlite'}"
    monkeypatch.setenv("SURVEY_BUNDLE", str(bundle.root))
    monkeypatch.setenv("SURVEY_DB", db)
    monkeypatch.setenv("SURVEY_ADMIN_PASSWORD", "let me in")
    store = open_store(db, create=True)
    store.load_items(bundle.items, bundle_seed=bundle.seed)
    for name in ("adm-keep", "adm-gone"):
        store.new_rater(name)
        complete(store, name)
    try:
        at = AppTest.from_file(APP, default_timeout=30).run()
        at.switch_page("views/admin.py").run()
        at.text_input[0].input("let me in")
        at.button[0].click().run()
        assert not at.exception and "No withdrawals so far." in [c.value for c in at.caption]
        at.selectbox(key="withdraw_rater").set_value("adm-gone")
        at.text_input(key="withdraw_confirm").input("adm-kee")  # a typo: nothing happens
        at.button(key="withdraw_go").click().run()
        assert "does not match" in at.error[0].value and not store.withdrawals()
        at.selectbox(key="withdraw_rater").set_value("adm-gone")
        at.text_input(key="withdraw_confirm").input("adm-gone")
        at.button(key="withdraw_go").click().run()
        assert not at.exception, at.exception
        assert at.success[0].value == "Rater adm-gone withdrawn: 4 answers removed."
        assert [w["rater_id"] for w in store.withdrawals()] == ["adm-gone"]
        assert set(store.ratings_frame()["rater_id"]) == {"adm-keep"}
        shown = at.dataframe[-1].value
        assert list(shown["rater_id"]) == ["adm-gone"] and int(shown["answers_removed"][0]) == 4
        assert at.selectbox(key="withdraw_rater").options == ["adm-keep"]  # only raters still in
    finally:
        st.cache_resource.clear()
        store.dispose()
