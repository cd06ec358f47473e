"""Survey storage: constraints, refusals, export, 25 raters at once, and a SIGKILL mid-run."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading

import pandas as pd
import pytest
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

from pipeline.common.errors import InputError
from survey_app.bundle import BuildConfig, build_bundle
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
