"""Fixtures shared by the survey app's AppTest modules: a survey database for the module's ``bundle``
fixture, with the app pointed at both through its environment variables."""

from __future__ import annotations

import pytest
import streamlit as st


@pytest.fixture
def db(bundle, tmp_path, monkeypatch):
    """A fresh SQLite survey database for this test, the app's SURVEY_BUNDLE/SURVEY_DB set, no admin password."""
    url = f"sqlite:///{tmp_path / 'survey.sqlite'}"
    monkeypatch.setenv("SURVEY_BUNDLE", str(bundle.root))
    monkeypatch.setenv("SURVEY_DB", url)
    monkeypatch.delenv("SURVEY_ADMIN_PASSWORD", raising=False)
    yield url
    st.cache_resource.clear()
