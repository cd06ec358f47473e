"""survey_app.storage against a real PostgreSQL server (slow; a throwaway cluster from
tests/helpers/postgres_server.py, skipped, saying why, where no PostgreSQL or psycopg can be had).

The storage API end to end (schema, items, raters, answers, withdrawal, export, design), the
database's own refusals, and concurrency as the server sees it: raters registering at once from
many threads (balanced assignment under ``SELECT ... FOR UPDATE``), two tabs of one crowd participant
arriving together, and the same answer sent twice at once. The browser-level 25-rater and kill -9
runs on PostgreSQL are in test_survey_load.py.
"""

from __future__ import annotations

import threading
from collections import Counter

import pandas as pd
import pytest

from pipeline.common.config import to_dict
from pipeline.common.errors import InputError
from postgres_server import postgres_url  # noqa: F401  (fixture)
from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import open_store

pytestmark = pytest.mark.slow

PID = "60a1b2c3d4e5f60718293a4b"  # a Prolific-style participant id (24 hex characters)


def _bundle(tmp_path, **cfg):
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "line", "flower"), sources=("pipeline", "oracle"))
    return build_bundle(trials, tmp_path / "bundle", BuildConfig(seed=2, attention_checks=1, **cfg))


def _store(url, bundle):
    store = open_store(url, create=True)
    store.load_items(bundle.items, bundle_seed=bundle.seed, bundle_config=to_dict(bundle.config))
    return store


def _answer_all(store, rater_id):
    n = 0
    while (nxt := store.next_item(rater_id)) is not None:
        _, item = nxt
        store.mark_shown(rater_id, item.id, visit="v1")
        v = item.expected or (n % 5 + 1)
        store.answer_item(rater_id, item.id, {"prompt": v, "quality": v})
        n += 1
    store.finish(rater_id)
    return n


def _in_threads(n, fn):
    """Run fn(i) in n threads released together; returns (results, errors) by index."""
    barrier = threading.Barrier(n)
    results, errors = [None] * n, [None] * n

    def run(i):
        barrier.wait()
        try:
            results[i] = fn(i)
        except Exception as e:  # noqa: BLE001 - reported by the test
            errors[i] = e

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    return results, errors


def test_survey_postgres_storage_end_to_end(postgres_url, tmp_path):
    bundle = _bundle(tmp_path, platform="prolific", completion_code="ABC123")
    store = _store(postgres_url, bundle)
    assert store.load_items(bundle.items, bundle_seed=bundle.seed, bundle_config=to_dict(bundle.config)) == 0
    again = open_store(postgres_url, create=True)  # a second server opening the same database
    assert again.load_items(bundle.items, bundle_seed=bundle.seed, bundle_config=to_dict(bundle.config)) == 0
    r1 = store.new_rater()
    r2 = store.arrive("prolific", PID, study_id="study_1", session_id="sess-1")
    assert r2 == PID and store.arrive("prolific", PID) == PID
    info = store.rater_info(PID)
    assert (info["platform"], info["study_id"], info["session_id"]) == ("prolific", "study_1", "sess-1")
    n_items = len(bundle.items)
    assert _answer_all(store, r1) == n_items and _answer_all(again, r2) == n_items
    item = store.order(r1)[0]
    with pytest.raises(InputError, match="already answered"):
        store.answer_item(r1, item, {"prompt": 1, "quality": 1})
    with pytest.raises(InputError):
        store.answer_item(r1, "no-such-item", {"prompt": 1})
    assert store.export_csv(tmp_path / "r.csv") == 2 * 2 * n_items
    df = pd.read_csv(tmp_path / "r.csv")
    assert df.groupby(["rater_id", "item_id", "question"]).size().max() == 1
    pid_rows = df[df["rater_id"] == PID]
    assert set(pid_rows["platform"]) == {"prolific"} and set(pid_rows["study_id"]) == {"study_1"}
    assert pid_rows["active_time_s"].notna().all() and pid_rows["time_on_item_s"].notna().all()
    assert len(store.design_rows()) == 2 * n_items
    removed = store.withdraw(r1, reason="asked by e-mail", by="test")
    assert removed == 2 * n_items and store.is_withdrawn(r1)
    assert [w["rater_id"] for w in store.withdrawals()] == [r1]
    store.export_csv(tmp_path / "after.csv")
    after = pd.read_csv(tmp_path / "after.csv")
    assert set(after["rater_id"]) == {PID} and len(after) == 2 * n_items  # nobody else's rows changed
    with pytest.raises(InputError):
        store.withdraw(r1)
    store.dispose()
    again.dispose()


def test_survey_postgres_concurrent_arrivals_balanced(postgres_url, tmp_path):
    """24 raters registering at once (K=2 of 6 shape items): every item assigned 8 times, none missing."""
    bundle = _bundle(tmp_path, items_per_rater=2)
    _store(postgres_url, bundle).dispose()
    stores = [open_store(postgres_url) for _ in range(4)]  # four "servers"
    results, errors = _in_threads(24, lambda i: stores[i % 4].new_rater())
    assert errors == [None] * 24, [repr(e) for e in errors if e]
    assert len(set(results)) == 24
    design = stores[0].design_rows()
    shape_counts = Counter(r["item_id"] for r in design if r["kind"] == "shape")
    assert sum(shape_counts.values()) == 48
    assert max(shape_counts.values()) - min(shape_counts.values()) <= 1, shape_counts
    for s in stores:
        s.dispose()


def test_survey_postgres_two_tabs_and_double_answers(postgres_url, tmp_path):
    """One participant's two tabs arriving at once register one rater; one answer sent from 8 threads
    at once is stored once."""
    bundle = _bundle(tmp_path, platform="prolific", completion_code="ABC123")
    _store(postgres_url, bundle).dispose()
    stores = [open_store(postgres_url) for _ in range(2)]
    results, errors = _in_threads(8, lambda i: stores[i % 2].arrive("prolific", PID, study_id="s1", session_id="x1"))
    assert errors == [None] * 8, [repr(e) for e in errors if e]
    assert set(results) == {PID}
    assert len([r for r in stores[0].rater_progress() if r["rater_id"] == PID]) == 1
    _, item = stores[0].next_item(PID)
    _, errors = _in_threads(8, lambda i: stores[i % 2].answer_item(PID, item.id, {"prompt": 3, "quality": 4}))
    assert sum(e is None for e in errors) == 1
    assert all(isinstance(e, InputError) for e in errors if e is not None), [repr(e) for e in errors if e]
    rows = [r for r in stores[0].ratings_rows() if r["item_id"] == item.id]
    assert sorted((r["question"], r["rating"]) for r in rows) == [("prompt", 3), ("quality", 4)]
    for s in stores:
        s.dispose()
