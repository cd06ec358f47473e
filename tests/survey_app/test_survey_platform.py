"""Crowd-platform mode (issue 19): Prolific and MTurk links, the completion code and the redirect.

The rater app runs under Streamlit's AppTest (no browser); bundles are built with
``--platform prolific|mturk`` settings. The browser test of the redirect is in test_survey_browser.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import streamlit as st
from streamlit.testing.v1 import AppTest

import survey_app
from pipeline.cli.main import main
from pipeline.common.errors import InputError
from survey_app.bundle import BuildConfig, build_bundle, load_bundle
from survey_app.crowd import completion, read_arrival
from survey_app.demo import make_demo_trials
from survey_app.storage import open_store

APP = str(Path(survey_app.__file__).with_name("app.py"))
PID = "5f3a9c2b1d4e6f7a8b9c0d1e"  # what a Prolific participant id looks like (24 hex characters)
STUDY, SESSION = "60aa11bb22cc33dd44ee55ff", "sess-0001"
WORKER = "A1B2C3D4E5F6G7"


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    return make_demo_trials(tmp_path_factory.mktemp("platform-trials"), shapes=("X", "flower"),
                            sources=("pipeline", "oracle"))


def _bundle(trials, root: Path, name: str, **cfg):
    return build_bundle(trials, root / name, BuildConfig(seed=13, attention_checks=1, **cfg))


@pytest.fixture(scope="module")
def bundles(trials, tmp_path_factory):
    root = tmp_path_factory.mktemp("platform-bundles")
    return {
        "prolific": _bundle(trials, root, "prolific", platform="prolific", completion_code="C0DE-OK",
                            failed_check_code="C0DE_FAIL"),
        "prolific-nofail": _bundle(trials, root, "prolific-nofail", platform="prolific", completion_code="ONLY1"),
        "mturk": _bundle(trials, root, "mturk", platform="mturk", completion_code="MTURK42"),
        "custom": _bundle(trials, root, "custom", platform="prolific", completion_code="CUST0M",
                          failed_check_code="CUSTFAIL",
                          completion_url="https://example.org/done?study=7&cc=CUST0M"),
        "none": _bundle(trials, root, "none"),
        "subset": _bundle(trials, root, "subset", platform="prolific", completion_code="SUB1", items_per_rater=2),
    }


@pytest.fixture
def serve(bundles, tmp_path, monkeypatch):
    """serve(name) points the app at that bundle and a fresh database; returns the database URL."""
    monkeypatch.delenv("SURVEY_ADMIN_PASSWORD", raising=False)

    def use(name: str) -> str:
        st.cache_resource.clear()
        url = f"sqlite:///{tmp_path / f'{name}.sqlite'}"
        monkeypatch.setenv("SURVEY_BUNDLE", str(bundles[name].root))
        monkeypatch.setenv("SURVEY_DB", url)
        return url

    yield use
    st.cache_resource.clear()


def open_link(**params) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=30)
    for k, v in params.items():
        at.query_params[k] = v
    return at.run()


def prolific_link(pid: str = PID) -> AppTest:
    return open_link(PROLIFIC_PID=pid, STUDY_ID=STUDY, SESSION_ID=SESSION)


def text_of(at: AppTest) -> str:
    parts = [e.value for kind in ("title", "markdown", "info", "success", "warning", "error", "code")
             for e in getattr(at, kind)]
    return "\n".join(str(p) for p in parts)


def agree(at: AppTest) -> None:
    assert not at.exception, at.exception
    assert at.title[0].value == "Rating clay shapes" and at.button[0].disabled
    at.checkbox(key="consent").check().run()
    at.button[0].click().run()
    assert not at.exception, at.exception
    assert at.title[0].value == "Instructions"
    at.button[0].click().run()


def rate_all(at: AppTest, bundle, *, fail_checks: bool = False) -> None:
    while at.radio:
        item = bundle.item(at.radio[0].key.split("_")[1])
        value = 3
        if item.kind == "attention":
            value = item.expected % 5 + 1 if fail_checks else item.expected
        at.radio[0].set_value(value)
        at.radio[1].set_value(value)
        at.button[0].click().run()
        assert not at.exception, at.exception


def link_buttons(at: AppTest) -> list:
    return [e.proto for e in at.get("link_button")]


def html_bodies(at: AppTest) -> str:
    return "\n".join(e.proto.body for e in at.get("html"))


def test_survey_platform_prolific_link_consents_registers_and_completes(serve, bundles):
    db = serve("prolific")
    at = prolific_link()
    assert "Prolific ID" in text_of(at)  # the consent says what is stored
    assert open_store(db).rater_progress() == []  # nothing registered before consent
    agree(at)
    assert set(at.query_params) == {"rater"} and at.query_params["rater"] == PID  # platform params gone
    info = open_store(db).rater_info(PID)
    assert (info["platform"], info["study_id"], info["session_id"]) == ("prolific", STUDY, SESSION)
    rate_all(at, bundles["prolific"])
    assert at.title[0].value == "Thank you!"
    assert any(c.value == "C0DE-OK" for c in at.code) and "C0DE-OK" in text_of(at)
    url = "https://app.prolific.com/submissions/complete?cc=C0DE-OK"
    assert [b.url for b in link_buttons(at)] == [url]
    body = html_bodies(at)
    assert json.dumps(url) in body and "window.location.assign" in body and f'href="{url}"' in body
    rows = open_store(db).ratings_rows()
    assert {r["rater_id"] for r in rows} == {PID} and len(rows) == 2 * len(bundles["prolific"].items)
    assert {(r["platform"], r["study_id"], r["session_id"]) for r in rows} == {("prolific", STUDY, SESSION)}


def test_survey_platform_returning_participant_resumes(serve, bundles):
    db = serve("prolific")
    at = prolific_link()
    agree(at)
    first = at.radio[0].key.split("_")[1]
    at.radio[0].set_value(2)
    at.radio[1].set_value(2)
    at.button[0].click().run()
    st.cache_resource.clear()
    again = prolific_link()  # the same Prolific link, later, in a new browser session
    assert not again.exception and again.query_params["rater"] == PID
    assert len(again.radio) == 2 and again.radio[0].key.split("_")[1] != first  # no consent again: next item
    assert len(open_store(db).rater_progress()) == 1
    rate_all(again, bundles["prolific"])
    assert any(c.value == "C0DE-OK" for c in again.code)
    done = prolific_link()  # and once finished, the end page again
    assert done.title[0].value == "Thank you!" and any(c.value == "C0DE-OK" for c in done.code)


def test_survey_platform_failed_attention_check_gets_the_other_code(serve, bundles):
    serve("prolific")
    at = prolific_link()
    agree(at)
    rate_all(at, bundles["prolific"], fail_checks=True)
    assert [c.value for c in at.code] == ["C0DE_FAIL"] and "C0DE-OK" not in text_of(at)
    assert [b.url for b in link_buttons(at)] == ["https://app.prolific.com/submissions/complete?cc=C0DE_FAIL"]
    serve("prolific-nofail")  # no failed-check code given: the normal code
    at = prolific_link("aaaabbbbccccdddd00001111")
    agree(at)
    rate_all(at, bundles["prolific-nofail"], fail_checks=True)
    assert [c.value for c in at.code] == ["ONLY1"]


def test_survey_platform_custom_completion_url(serve, bundles):
    serve("custom")
    at = prolific_link()
    agree(at)
    rate_all(at, bundles["custom"], fail_checks=True)
    assert [b.url for b in link_buttons(at)] == ["https://example.org/done?study=7&cc=CUSTFAIL"]


def test_survey_platform_withdrawn_participant_sees_that(serve, bundles):
    db = serve("prolific")
    at = prolific_link()
    agree(at)
    at.radio[0].set_value(4)
    at.radio[1].set_value(4)
    at.button[0].click().run()
    assert open_store(db).withdraw(PID) == 2
    for again in (prolific_link(), open_link(rater=PID)):
        assert not again.exception
        assert "withdrew" in text_of(again) and "removed" in text_of(again)
        assert not again.radio and not again.button and not again.checkbox
    assert open_store(db).ratings_rows() == []


def test_survey_platform_mturk_preview_then_accept(serve, bundles):
    db = serve("mturk")
    at = open_link(assignmentId="ASSIGNMENT_ID_NOT_AVAILABLE", hitId="3HIT00")
    assert not at.exception and "preview" in text_of(at).lower()
    assert not at.button and not at.checkbox and "MTurk" in text_of(at)
    assert open_store(db).rater_progress() == []
    at = open_link(workerId=WORKER, assignmentId="3ASSIGN9", hitId="3HIT00")
    agree(at)
    assert at.query_params["rater"] == WORKER
    info = open_store(db).rater_info(WORKER)
    assert (info["platform"], info["study_id"], info["session_id"]) == ("mturk", "3HIT00", "3ASSIGN9")
    rate_all(at, bundles["mturk"])
    assert [c.value for c in at.code] == ["MTURK42"] and not link_buttons(at)  # MTurk: enter the code
    assert "window.location" not in html_bodies(at)


@pytest.mark.parametrize("params,bundle,words", [
    ({"PROLIFIC_PID": PID}, "none", "not run through Prolific"),
    ({"workerId": WORKER, "assignmentId": "X1", "hitId": "H1"}, "none", "not run through MTurk"),
    ({"workerId": WORKER, "assignmentId": "X1"}, "prolific", "not run through MTurk"),
    ({"PROLIFIC_PID": "{{%PROLIFIC_PID%}}"}, "prolific", "not valid"),
    ({"PROLIFIC_PID": "x" * 65}, "prolific", "not valid"),
    ({"PROLIFIC_PID": PID, "SESSION_ID": "a b"}, "prolific", "not valid"),
    ({"STUDY_ID": STUDY}, "prolific", "no PROLIFIC_PID"),
    ({"workerId": "lowercase1", "assignmentId": "X1"}, "mturk", "not valid"),
    ({}, "prolific", "open it from your Prolific study page"),
], ids=["pid-on-none", "mturk-on-none", "mturk-on-prolific", "placeholder", "too-long", "bad-session",
        "no-pid", "bad-worker", "no-id-on-prolific"])
def test_survey_platform_bad_links_get_a_clear_page(serve, params, bundle, words):
    db = serve(bundle)
    at = open_link(**params)
    assert not at.exception, at.exception
    assert words in text_of(at), text_of(at)
    assert not at.button and not at.checkbox and not at.radio  # nothing to start
    assert open_store(db).rater_progress() == []


def test_survey_platform_none_bundle_is_unchanged(serve, bundles):
    serve("none")
    at = open_link()
    agree(at)
    rate_all(at, bundles["none"])
    assert at.title[0].value == "Thank you!" and not at.code and not link_buttons(at)
    assert "You can close this page now." in text_of(at)


def test_survey_platform_items_per_rater_on_the_pages(serve, bundles):
    serve("subset")  # 4 shape items, 2 per rater, plus the attention check
    at = prolific_link()
    assert "You will see **3 images**" in text_of(at)
    agree(at)
    assert at.progress[0].proto.text == "Shape 1 of 3"
    rate_all(at, bundles["subset"])
    assert [c.value for c in at.code] == ["SUB1"]


# --- the config and the helpers -----------------------------------------------------------------

def test_survey_platform_completion_rules():
    cfg = BuildConfig(platform="prolific", completion_code="OK1", failed_check_code="BAD1")
    url = "https://app.prolific.com/submissions/complete?cc={}"
    assert completion(cfg, True) == ("OK1", url.format("OK1"))
    assert completion(cfg, None) == ("OK1", url.format("OK1"))  # no attention checks answered
    assert completion(cfg, False) == ("BAD1", url.format("BAD1"))
    assert completion(BuildConfig(), False) is None
    other = BuildConfig(platform="prolific", completion_code="OK1", completion_url="https://x.org/end")
    assert completion(other, False) == ("OK1", "https://x.org/end")
    assert completion(BuildConfig(platform="mturk", completion_code="M1"), True) == ("M1", None)


def test_survey_platform_read_arrival():
    a = read_arrival({"PROLIFIC_PID": PID, "STUDY_ID": STUDY, "SESSION_ID": SESSION, "other": "x"})
    assert (a.platform, a.participant, a.study_id, a.session_id, a.preview) == ("prolific", PID, STUDY, SESSION, False)
    assert read_arrival({"rater": "abcd"}) is None and read_arrival({}) is None
    p = read_arrival({"assignmentId": "ASSIGNMENT_ID_NOT_AVAILABLE", "hitId": "H1"})
    assert p.preview and p.platform == "mturk"
    with pytest.raises(InputError, match="both Prolific and MTurk"):
        read_arrival({"PROLIFIC_PID": PID, "workerId": WORKER})


def test_survey_platform_manifest_records_the_fields(bundles):
    cfg = load_bundle(bundles["prolific"].root).config
    assert (cfg.platform, cfg.completion_code, cfg.failed_check_code) == ("prolific", "C0DE-OK", "C0DE_FAIL")
    assert cfg.completion_url == "https://app.prolific.com/submissions/complete?cc=C0DE-OK"
    assert load_bundle(bundles["mturk"].root).config.completion_url is None


@pytest.mark.parametrize("flags,flag", [
    (["--platform", "qualtrics"], "platform"),
    (["--platform", "prolific"], "completion-code"),
    (["--platform", "prolific", "--completion-code", "has space"], "completion-code"),
    (["--platform", "prolific", "--completion-code", "x" * 65], "completion-code"),
    (["--platform", "mturk", "--completion-code", "OK", "--failed-check-code", "b@d"], "failed-check-code"),
    (["--platform", "prolific", "--completion-code", "OK", "--completion-url", "javascript:alert(1)"],
     "completion-url"),
    (["--platform", "prolific", "--completion-code", "OK", "--completion-url", "ftp://x.org/"], "completion-url"),
    (["--platform", "prolific", "--completion-code", "OK", "--completion-url", 'https://x.org/"><script>'],
     "completion-url"),
    (["--completion-code", "OK"], "completion-code"),
    (["--items-per-rater", "0"], "items-per-rater"),
    (["--items-per-rater", "5"], "items-per-rater"),  # 4 shape items
    (["--assignment-timeout", "0"], "assignment-timeout"),
    (["--assignment-timeout", "nan"], "assignment-timeout"),
])
def test_survey_platform_build_flags_are_checked(trials, tmp_path, capsys, flags, flag):
    out = tmp_path / "b"
    assert main(["survey", "build", *map(str, trials), "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"field '{flag}'" in err[0], err
    assert not out.exists()


def test_survey_platform_build_flags_reach_the_manifest(trials, tmp_path, capsys):
    out = tmp_path / "b"
    rc = main(["survey", "build", *map(str, trials), "--out", str(out), "--platform", "prolific",
               "--completion-code", "ABC123", "--failed-check-code", "NOPE9", "--items-per-rater", "2",
               "--assignment-timeout", "900", "--attention-checks", "1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "PROLIFIC_PID={{%PROLIFIC_PID%}}" in text and "ABC123" in text
    cfg = json.loads((out / "manifest.json").read_text())["config"]
    assert cfg["platform"] == "prolific" and cfg["completion_code"] == "ABC123"
    assert cfg["failed_check_code"] == "NOPE9" and cfg["items_per_rater"] == 2
    assert cfg["assignment_timeout_s"] == 900.0
    assert cfg["completion_url"] == "https://app.prolific.com/submissions/complete?cc=ABC123"
