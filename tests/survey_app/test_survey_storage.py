"""Survey storage: constraints, refusals, export, 25 raters at once, a SIGKILL mid-run, platform ids,
active time, the first item, and opening a database made before issue 19."""

from __future__ import annotations

import hashlib
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading

from datetime import datetime, timedelta, timezone

import pandas as pd
import pytest
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

import survey_app.storage as storage
from analysis.ratings import load_ratings
from pipeline.common.errors import InputError
from pipeline.common.seeding import make_rng
from survey_app.bundle import BuildConfig, Item, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.ordering import item_order
from survey_app.storage import QUESTIONS, RATING_COLUMNS, SqliteStore, SurveyStore, open_store, storage_backends


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey")
    trials = make_demo_trials(root / "trials", shapes=("X", "line", "pyramid"), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=11, attention_checks=1))


@pytest.fixture
def store(bundle, tmp_path):
    s = open_store(f"sqlite:///{tmp_path / 's.sqlite'}", create=True)
    s.load_items(bundle.items, bundle_seed=bundle.seed)
    yield s
    s.dispose()


def rating_for(rater: str, item: str, question: str) -> int:
    """A deterministic rating in 1..5 that differs between raters, items and questions."""
    return sum(map(ord, f"{rater}/{item}/{question}")) % 5 + 1


def test_survey_storage_is_sqlite_wal_with_constraints(store, tmp_path):
    assert isinstance(store, SqliteStore)
    con = sqlite3.connect(tmp_path / "s.sqlite")
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()
    rater = store.new_rater("rater-1")
    item = store.order(rater)[0]
    # the database itself refuses what the API refuses, even when the API is bypassed
    bad = [
        ("INSERT INTO answers (rater_id, item_id, question, rating, answered_at) VALUES (:r, :i, 'prompt', 6, 't')", {}),
        ("INSERT INTO answers (rater_id, item_id, question, rating, answered_at) VALUES (:r, :i, 'prompt', 0, 't')", {}),
        ("INSERT INTO answers (rater_id, item_id, question, rating, answered_at) VALUES (:r, :i, 'colour', 3, 't')", {}),
        ("INSERT INTO answers (rater_id, item_id, question, rating, answered_at) VALUES (:r, 'nope', 'prompt', 3, 't')", {}),
    ]
    for sql, _ in bad:
        with pytest.raises(IntegrityError):
            with store.engine.begin() as conn:
                conn.execute(text(sql), {"r": rater, "i": item})
    store.answer(rater, item, "prompt", 3)
    with pytest.raises(IntegrityError):  # UNIQUE(rater_id, item_id, question)
        with store.engine.begin() as conn:
            conn.execute(text("INSERT INTO answers (rater_id, item_id, question, rating, answered_at) "
                              "VALUES (:r, :i, 'prompt', 4, 't')"), {"r": rater, "i": item})
    assert [(r["question"], r["rating"]) for r in store.ratings_rows()] == [("prompt", 3)]


def test_survey_storage_refuses_bad_answers_and_unknown_items(store):
    rater = store.new_rater("rater-2")
    item = store.order(rater)[0]
    for rating in (0, 6, -1, 3.5, "3", True, None):
        with pytest.raises(InputError, match="rating"):
            store.answer(rater, item, "prompt", rating)
    with pytest.raises(InputError, match="question"):
        store.answer(rater, item, "colour", 3)
    with pytest.raises(InputError, match="unknown item"):
        store.answer(rater, "0123456789ab", "prompt", 3)
    with pytest.raises(InputError, match="unknown rater"):
        store.answer("nobody-here", item, "prompt", 3)
    with pytest.raises(InputError, match="unknown item"):
        store.get_item("0123456789ab")
    store.answer_item(rater, item, {"prompt": 2, "quality": 5})
    with pytest.raises(InputError, match="already answered"):
        store.answer(rater, item, "quality", 1)
    with pytest.raises(InputError, match="already registered"):
        store.new_rater("rater-2")
    with pytest.raises(InputError, match="rater id"):
        store.new_rater("x y")
    rows = store.ratings_rows()
    assert sorted((r["question"], r["rating"]) for r in rows) == [("prompt", 2), ("quality", 5)]


def test_survey_storage_order_recorded_and_resumable(store, bundle):
    ids = [it.id for it in bundle.items]
    a, b = store.new_rater("rater-a"), store.new_rater("rater-b")
    assert store.order(a) == item_order(ids, bundle.seed, a) != store.order(b)
    first = store.next_item(a)
    assert first[0] == 1 and first[1].id == store.order(a)[0]
    for item in store.order(a)[:2]:
        store.answer_item(a, item, {"prompt": 4, "quality": 2})
    store.answer(a, store.order(a)[2], "prompt", 1)  # half an item: still the next one
    reopened = open_store(store.url)
    pos, item = reopened.next_item(a)
    assert (pos, item.id) == (3, store.order(a)[2])
    assert reopened.answered_questions(a, item.id) == {"prompt"}
    assert reopened.progress(a) == (2, len(ids))
    positions = {(r["item_id"], r["position"]) for r in reopened.ratings_rows()}
    assert positions == {(i, p) for p, i in enumerate(store.order(a)[:3], 1)}
    reopened.dispose()


def test_survey_storage_refuses_another_bundle(store, bundle, tmp_path):
    assert store.load_items(bundle.items, bundle_seed=bundle.seed) == 0  # same bundle: a no-op
    with pytest.raises(InputError, match="another bundle"):
        store.load_items(bundle.items[:-1], bundle_seed=bundle.seed)
    with pytest.raises(InputError, match="another bundle"):
        store.load_items(bundle.items, bundle_seed=bundle.seed + 1)


def test_survey_storage_backends_registry(bundle, tmp_path):
    assert storage_backends.names() == ["sqlalchemy", "sqlite"]
    with pytest.raises(InputError, match="Available: sqlalchemy, sqlite"):
        open_store(f"sqlite:///{tmp_path / 'x.sqlite'}", backend="postgres")
    generic = open_store(f"sqlite:///{tmp_path / 'g.sqlite'}", backend="sqlalchemy", create=True)
    assert type(generic) is SurveyStore
    generic.load_items(bundle.items, bundle_seed=bundle.seed)
    r = generic.new_rater("generic-1")
    generic.answer(r, generic.order(r)[0], "quality", 5)
    assert len(generic.ratings_rows()) == 1
    assert isinstance(open_store(tmp_path / "p.sqlite"), SqliteStore)  # a bare path is a SQLite file
    with pytest.raises(InputError, match="driver"):
        open_store("postgresql+nosuchdriver://u:secret@localhost/db")


def test_survey_export_table_for_analysis(store, bundle, tmp_path):
    n = store.export_csv(tmp_path / "empty.csv")
    assert n == 0
    assert (tmp_path / "empty.csv").read_text().splitlines() == [",".join(RATING_COLUMNS)]
    rater = store.new_rater("rater-x")
    by_id = {it.id: it for it in bundle.items}
    for item in store.order(rater):
        store.mark_shown(rater, item)
        store.answer_item(rater, item, {q: rating_for(rater, item, q) for q in QUESTIONS})
    store.finish(rater)
    store.export_csv(tmp_path / "r.csv")
    df = pd.read_csv(tmp_path / "r.csv")
    assert list(df.columns) == list(RATING_COLUMNS)
    assert len(df) == 2 * len(bundle.items) and set(df["question"]) == set(QUESTIONS)
    assert df["rating"].between(1, 5).all() and df["rating"].dtype.kind == "i"
    for row in df.itertuples():
        assert row.rating == rating_for(rater, row.item_id, row.question)
        assert row.source == by_id[row.item_id].source and row.shape == by_id[row.item_id].shape
        assert row.shown_at <= row.answered_at
    assert df["attention_check"].sum() == 2  # one attention item, two questions
    clean = store.ratings_frame(drop_attention=True)
    assert len(clean) == 2 * (len(bundle.items) - 1) and set(clean["source"]) == {"pipeline", "oracle"}


WORKER = textwrap.dedent("""
    import sys, threading
    from survey_app.storage import open_store
    from pipeline.common.errors import InputError
    url, names = sys.argv[1], sys.argv[2].split(",")
    def rating_for(rater, item, question):
        return sum(map(ord, f"{rater}/{item}/{question}")) % 5 + 1
    errors = []
    barrier = threading.Barrier(len(names))
    def rate(name):
        try:
            store = open_store(url)
            rater = store.new_rater(name)
            barrier.wait()
            order = store.order(rater)
            for item in order:
                for q in ("prompt", "quality"):
                    store.answer(rater, item, q, rating_for(rater, item, q))
            try:
                store.answer(rater, order[0], "prompt", 1)
                errors.append(f"{name}: a second answer was accepted")
            except InputError:
                pass
        except Exception as e:
            errors.append(f"{name}: {type(e).__name__}: {e}")
    threads = [threading.Thread(target=rate, args=(n,)) for n in names]
    [t.start() for t in threads]
    [t.join() for t in threads]
    print("\\n".join(errors) or "ok")
    sys.exit(1 if errors else 0)
""")


def test_survey_storage_25_raters_at_once(store, bundle, tmp_path):
    """25 raters in 3 processes of 8-9 threads on one SQLite file: every answer stored exactly once."""
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    names = [f"rater-{i:02d}" for i in range(25)]
    procs = [subprocess.Popen([sys.executable, str(script), store.url, ",".join(names[k::3])],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for k in range(3)]
    outs = [p.communicate(timeout=120)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    df = store.ratings_frame()
    n_items = len(bundle.items)
    assert len(df) == 25 * n_items * 2
    assert not df.duplicated(["rater_id", "item_id", "question"]).any()
    assert sorted(df["rater_id"].unique()) == names
    for row in df.itertuples():
        assert row.rating == rating_for(row.rater_id, row.item_id, row.question)
    assert all(r["answered"] == n_items for r in store.rater_progress())


KILLED = textwrap.dedent("""
    import sys
    from survey_app.storage import open_store
    store = open_store(sys.argv[1])
    n = 0
    while True:
        rater = store.new_rater(f"loop-{n:04d}")
        n += 1
        for item in store.order(rater):
            for q in ("prompt", "quality"):
                store.answer(rater, item, q, 3)
                print(rater, item, q, flush=True)
""")


def test_survey_storage_sigkill_loses_only_the_answer_in_flight(store, tmp_path):
    script = tmp_path / "killed.py"
    script.write_text(KILLED)
    proc = subprocess.Popen([sys.executable, str(script), store.url], stdout=subprocess.PIPE, text=True)
    acked = []
    timer = threading.Timer(60, proc.kill)  # bounded even if the child hangs
    timer.start()
    try:
        for line in proc.stdout:
            acked.append(tuple(line.split()))
            if len(acked) >= 40:
                proc.send_signal(signal.SIGKILL)
                break
        rest = proc.stdout.read()
    finally:
        timer.cancel()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    acked += [tuple(line.split()) for line in rest.splitlines() if len(line.split()) == 3]
    after = open_store(store.url)
    stored = {(r["rater_id"], r["item_id"], r["question"]) for r in after.ratings_rows()}
    assert set(acked) <= stored  # nothing acknowledged is lost
    assert len(stored - set(acked)) <= 1  # at most the answer in flight committed before its ack
    con = sqlite3.connect(str(tmp_path / "s.sqlite"))
    assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    con.close()
    r = after.new_rater("after-kill")  # the file is still writable
    after.answer(r, after.order(r)[0], "prompt", 5)
    after.dispose()


def test_survey_storage_flags_failed_attention_checks(store, bundle):
    check = next(it for it in bundle.items if it.kind == "attention")
    good, bad = store.new_rater("careful"), store.new_rater("careless")
    for rater in (good, bad):
        for item in store.order(rater):
            value = check.expected if (item == check.id and rater == good) else \
                (check.expected % 5 + 1 if item == check.id else 3)
            store.answer_item(rater, item, {"prompt": value, "quality": value})
    df = store.ratings_frame()
    assert df.groupby("rater_id")["rater_attention_passed"].first().to_dict() == {"careful": True, "careless": False}
    assert df.loc[df["item_id"] == check.id, "attention_check"].all()
    assert set(store.ratings_frame(drop_failed_raters=True)["rater_id"]) == {"careful"}
    assert {r["rater_id"]: r["attention_passed"] for r in store.rater_progress()} == {"careful": True, "careless": False}


# --- issue 19: platform ids, active time, attention never first, upgrade of an older database -------

OLD_SCHEMA = """
CREATE TABLE survey_meta ("key" VARCHAR(64) NOT NULL, value TEXT NOT NULL, PRIMARY KEY ("key"));
CREATE TABLE items (item_id VARCHAR(64) NOT NULL, kind VARCHAR(16) NOT NULL, image VARCHAR(255) NOT NULL,
    shape VARCHAR(255) NOT NULL, prompt TEXT NOT NULL, source VARCHAR(64) NOT NULL, trial TEXT NOT NULL,
    expected INTEGER, instruction TEXT, PRIMARY KEY (item_id),
    CONSTRAINT ck_items_kind CHECK (kind IN ('shape', 'attention')),
    CONSTRAINT ck_items_expected CHECK (expected IS NULL OR expected BETWEEN 1 AND 5));
CREATE TABLE raters (rater_id VARCHAR(64) NOT NULL, created_at VARCHAR(32) NOT NULL, finished_at VARCHAR(32),
    PRIMARY KEY (rater_id));
CREATE TABLE assignments (rater_id VARCHAR(64) NOT NULL, item_id VARCHAR(64) NOT NULL, position INTEGER NOT NULL,
    assigned_at VARCHAR(32) NOT NULL, shown_at VARCHAR(32),
    CONSTRAINT pk_assignments PRIMARY KEY (rater_id, position),
    CONSTRAINT uq_assignments_rater_item UNIQUE (rater_id, item_id),
    CONSTRAINT ck_assignments_position CHECK (position >= 1),
    FOREIGN KEY(rater_id) REFERENCES raters (rater_id), FOREIGN KEY(item_id) REFERENCES items (item_id));
CREATE TABLE answers (answer_id INTEGER NOT NULL, rater_id VARCHAR(64) NOT NULL, item_id VARCHAR(64) NOT NULL,
    question VARCHAR(16) NOT NULL, rating INTEGER NOT NULL, shown_at VARCHAR(32), answered_at VARCHAR(32) NOT NULL,
    PRIMARY KEY (answer_id),
    CONSTRAINT fk_answers_assignment FOREIGN KEY(rater_id, item_id) REFERENCES assignments (rater_id, item_id),
    CONSTRAINT ck_answers_rating CHECK (rating BETWEEN 1 AND 5),
    CONSTRAINT ck_answers_question CHECK (question IN ('prompt', 'quality')),
    CONSTRAINT uq_answers_rater_item_question UNIQUE (rater_id, item_id, question),
    FOREIGN KEY(rater_id) REFERENCES raters (rater_id), FOREIGN KEY(item_id) REFERENCES items (item_id));
"""


def old_database(path, bundle) -> None:
    """A survey database as the code before issue 19 made it, with one rater who answered one item."""
    con = sqlite3.connect(path)
    con.executescript(OLD_SCHEMA)
    for i in bundle.items:
        con.execute("INSERT INTO items VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (i.id, i.kind, i.image, i.shape, i.prompt, i.source, i.trial, i.expected, i.instruction))
    it = sorted(bundle.items, key=lambda i: i.id)[0]  # the item at position 1, answered
    digest = hashlib.sha256("\n".join(sorted(i.id for i in bundle.items)).encode()).hexdigest()
    con.executemany("INSERT INTO survey_meta VALUES (?, ?)", [
        ("bundle_digest", digest), ("bundle_seed", str(bundle.seed)), ("created_at", "2026-01-01T00:00:00.000+00:00"),
        ("bundle_config", '{"attention_checks": 1, "camera": "iso", "px": 512, "seed": 11}')])
    con.execute("INSERT INTO raters VALUES ('old-rater', '2026-01-01T00:00:01.000+00:00', NULL)")
    for p, item in enumerate(sorted(i.id for i in bundle.items), 1):
        con.execute("INSERT INTO assignments VALUES ('old-rater', ?, ?, '2026-01-01T00:00:01.000+00:00', NULL)",
                    (item, p))
    con.execute("UPDATE assignments SET shown_at = '2026-01-01T00:00:02.000+00:00' WHERE item_id = ?", (it.id,))
    for q, v in (("prompt", 4), ("quality", 2)):
        con.execute("INSERT INTO answers (rater_id, item_id, question, rating, shown_at, answered_at) "
                    "VALUES ('old-rater', ?, ?, ?, '2026-01-01T00:00:02.000+00:00', '2026-01-01T00:00:09.500+00:00')",
                    (it.id, q, v))
    con.commit()
    con.close()


def test_survey_storage_upgrades_a_database_made_before_issue_19(bundle, tmp_path):
    path = tmp_path / "old.sqlite"
    old_database(path, bundle)
    store = open_store(f"sqlite:///{path}", create=True)  # adds what is missing, keeps every row
    con = sqlite3.connect(path)
    cols = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in ("raters", "assignments", "answers")}
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    con.close()
    assert {"platform", "study_id", "session_id", "withdrawn_at"} <= cols["raters"]
    assert {"visit_shown_at", "visit_id"} <= cols["assignments"] and "visit_shown_at" in cols["answers"]
    assert "withdrawals" in tables
    assert store.load_items(bundle.items, bundle_seed=bundle.seed) == 0  # the same bundle: accepted
    rows = store.ratings_rows()
    assert [(r["question"], r["rating"]) for r in rows] == [("prompt", 4), ("quality", 2)]
    assert rows[0]["platform"] == "none" and rows[0]["time_on_item_s"] == 7.5 and rows[0]["active_time_s"] is None
    assert store.design_config() == {"items_per_rater": None, "assignment_timeout_s": 3600.0}
    assert store.next_item("old-rater")[0] == 2  # resumes where it was
    new = store.new_rater("new-rater")
    store.mark_shown(new, store.order(new)[0], visit="v1")
    store.answer_item(new, store.order(new)[0], {"prompt": 1, "quality": 1})
    assert store.withdraw("old-rater") == 2 and {r["rater_id"] for r in store.ratings_rows()} == {new}
    open_store(f"sqlite:///{path}", create=True).dispose()  # opening again: nothing left to add


def test_survey_storage_refuses_an_old_table_it_cannot_complete(tmp_path):
    path = tmp_path / "odd.sqlite"
    con = sqlite3.connect(path)
    con.executescript(OLD_SCHEMA + "CREATE TABLE withdrawals (rater_id VARCHAR(64) PRIMARY KEY, "
                                   "withdrawn_at VARCHAR(32) NOT NULL);")
    con.close()
    with pytest.raises(InputError, match="withdrawals.*answers_removed.*new database"):
        open_store(f"sqlite:///{path}", create=True)


def test_survey_storage_active_time_leaves_out_the_break(store, monkeypatch):
    clock = [datetime(2026, 5, 4, 9, 0, tzinfo=timezone.utc)]
    monkeypatch.setattr(storage, "now_iso", lambda: clock[0].isoformat(timespec="milliseconds"))
    rater = store.new_rater("visit-rater")
    item, other = store.order(rater)[:2]
    store.mark_shown(rater, item, visit="visit-A")
    clock[0] += timedelta(seconds=20)
    store.mark_shown(rater, item, visit="visit-A")  # a rerun in the same visit changes nothing
    clock[0] += timedelta(hours=2)  # a break; then the link again in a new browser session
    store.mark_shown(rater, item, visit="visit-B")
    clock[0] += timedelta(seconds=12.25)
    store.answer_item(rater, item, {"prompt": 3, "quality": 4})
    store.mark_shown(rater, other)  # no visit given: the first showing is also the visit's
    clock[0] += timedelta(seconds=3)
    store.answer_item(rater, other, {"prompt": 3, "quality": 4})
    df = store.ratings_frame()
    first = df[df["item_id"] == item]
    assert (first["time_on_item_s"] == 2 * 3600 + 20 + 12.25).all()  # raw: the break included
    assert (first["active_time_s"] == 12.25).all()  # within the visit that answered
    assert (first["shown_at"] == "2026-05-04T09:00:00.000+00:00").all()
    assert (first["visit_shown_at"] == "2026-05-04T11:00:20.000+00:00").all()
    second = df[df["item_id"] == other]
    assert (second["time_on_item_s"] == 3.0).all() and (second["active_time_s"] == 3.0).all()
    assert df["time_on_item_s"].dtype == float and df["active_time_s"].dtype == float
    with pytest.raises(InputError, match="visit"):
        store.mark_shown(rater, item, visit="x" * 200)


def test_survey_storage_platform_ids(store, tmp_path):
    pid = "5f9c2a1b3c4d5e6f7a8b9c0d"
    r = store.new_rater(pid, platform="prolific", study_id="study_1", session_id="sess-1")
    assert r == pid and store.rater_info(pid)["platform"] == "prolific"
    assert store.arrive("prolific", pid, study_id="other", session_id="sess-2") == pid  # recorded ones stay
    info = store.rater_info(pid)
    assert (info["study_id"], info["session_id"], info["withdrawn_at"]) == ("study_1", "sess-1", None)
    w = store.arrive("mturk", "A1B2C3D4E5F6G7")
    assert store.rater_info(w)["study_id"] is None
    assert store.arrive("mturk", "A1B2C3D4E5F6G7", study_id="HIT9", session_id="ASSIGN9") == w
    assert (store.rater_info(w)["study_id"], store.rater_info(w)["session_id"]) == ("HIT9", "ASSIGN9")
    for bad in ({"platform": "prolific", "platform_id": "has space"}, {"platform": "prolific", "platform_id": ""},
                {"platform": "mturk", "platform_id": "a1b2c3d4e5"}, {"platform": "mturk", "platform_id": "SHORT"},
                {"platform": "mturk", "platform_id": "A" * 65}, {"platform": "qualtrics", "platform_id": "X1234567"}):
        with pytest.raises(InputError):
            store.arrive(**bad)
    with pytest.raises(InputError, match="study_id"):
        store.arrive("prolific", "abc123", study_id="no spaces here")
    with pytest.raises(InputError, match="session_id"):
        store.new_rater("abc1234", platform="prolific", session_id="x" * 129)
    assert store.rater_info("nobody") is None and store.rater_info("no such; id") is None
    store.answer_item(pid, store.order(pid)[0], {"prompt": 2, "quality": 3})
    df = store.ratings_frame()
    assert set(df[["platform", "study_id", "session_id"]].itertuples(index=False, name=None)) == \
        {("prolific", "study_1", "sess-1")}
    path = tmp_path / "p.csv"
    store.export_csv(path)
    assert len(load_ratings(path)) == 2  # analysis reads the export with its new columns


def test_survey_storage_two_tabs_arriving_at_once_make_one_rater(store):
    for round_ in range(5):
        pid = f"{round_:02d}aa11bb22cc33dd44ee55ff"
        barrier = threading.Barrier(2)
        got, errors = [], []

        def go():
            try:
                s = open_store(store.url)
                barrier.wait(timeout=30)
                got.append(s.arrive("prolific", pid, study_id="S1"))
                s.dispose()
            except Exception as e:  # asserted on below
                errors.append(repr(e))

        threads = [threading.Thread(target=go) for _ in range(2)]
        [t.start() for t in threads]
        [t.join(timeout=60) for t in threads]
        assert not errors and got == [pid, pid]
        assert [r["rater_id"] for r in store.rater_progress()].count(pid) == 1
        assert len(store.order(pid)) == len(store.items())


def test_survey_storage_attention_check_is_never_first(tmp_path):
    items = [Item(id=f"s{i}", image="x.png", shape="X", prompt="p", source="pipeline", trial="t") for i in range(3)]
    items += [Item(id=f"a{i}", image="x.png", shape="X", prompt="", source="attention-check", trial="",
                   kind="attention", expected=3, instruction="choose 3") for i in range(2)]
    store = open_store(f"sqlite:///{tmp_path / 'first.sqlite'}", create=True)
    store.load_items(items, bundle_seed=0)
    ids = sorted(it.id for it in items)
    raters = [f"first-{n:03d}" for n in range(100)]
    # the plain seeded permutation (the order before this fix) opens with a check for many of them
    raw_first = [ids[int(make_rng(0, "survey-order", r).permutation(len(ids))[0])] for r in raters]
    assert sum(f.startswith("a") for f in raw_first) > 10
    for r in raters:
        order = store.order(store.new_rater(r))
        assert order[0].startswith("s"), (r, order)
        assert sorted(order) == ids
        assert order == item_order(ids, 0, r, attention=["a0", "a1"])
    assert item_order(["a0", "a1"], 0, "only-checks", attention=["a0", "a1"])  # no shape item: any order
