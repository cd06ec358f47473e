"""The rerun guard: a page that reruns itself without end stops on the guard's first pass past 40
runs in 5 s (a person cannot click that fast), instead of keeping a server busy after its browser
has gone; the rate counting itself on a fake clock."""

from __future__ import annotations

from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

import survey_app
from survey_app import rater_view
from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.rerun_guard import RerunLimit, over_limit

APP = str(Path(survey_app.__file__).with_name("app.py"))


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey-guard")
    trials = make_demo_trials(root / "trials", shapes=("X",), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=2))


def test_the_rate_is_counted_over_a_sliding_window():
    t = [0.0]
    state: dict = {}
    limit = RerunLimit(runs=3, window_s=1.0)
    runs = [over_limit(state, limit, clock=lambda: t[0]) for _ in range(3)]
    assert runs == [False, False, False]
    assert over_limit(state, limit, clock=lambda: t[0])  # a 4th run in the same second
    t[0] = 1.5  # the first four have left the window
    assert not over_limit(state, limit, clock=lambda: t[0])


def test_a_page_that_reruns_forever_stops_at_the_guard(bundle, db, monkeypatch):
    from survey_app.storage import open_store

    store = open_store(db, create=True)
    store.load_items(bundle.items, bundle_seed=bundle.seed)
    rater = store.new_rater()
    calls = []

    def looping_instructions(total):  # what a Streamlit rerun bug would do on the instructions page
        calls.append(total)
        st.rerun()

    monkeypatch.setattr(rater_view, "instructions_page", looping_instructions)
    at = AppTest.from_file(APP, default_timeout=60)
    at.query_params["rater"] = rater
    at.run()
    assert any("reloaded itself too often" in w.value for w in at.warning)
    assert len(calls) == RerunLimit().runs  # the guard's run is the 41st: it reruns nothing
