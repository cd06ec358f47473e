"""Balanced assignment (items_per_rater=K): near-equal counts per item, timeouts, the recorded design."""

from __future__ import annotations

import json
import threading
from collections import Counter
from datetime import datetime, timedelta, timezone

import numpy as np
import pandas as pd
import pytest
from sqlalchemy import event
from sqlalchemy.dialects import postgresql, sqlite

import survey_app.storage as storage
from pipeline.cli.main import main
from pipeline.common.errors import InputError
from survey_app.assignment import DesignConfig, balanced_order, choose_items, live_counts
from survey_app.ordering import item_order
from survey_app.storage import DESIGN_COLUMNS, design_lock_statement, open_store
from survey_items import complete, make_items

SEED = 7


def make_store(path, items, k, timeout_s=3600.0):
    store = open_store(f"sqlite:///{path}", create=True)
    store.load_items(items, bundle_seed=SEED, bundle_config={"seed": SEED, "items_per_rater": k,
                                                              "assignment_timeout_s": timeout_s})
    return store


def finished_counts(store) -> Counter:
    """shape item -> how many finished raters answered it fully (from the design table)."""
    done = {r["rater_id"] for r in store.rater_progress() if r["finished_at"]}
    c = Counter({it.id: 0 for it in store.items() if it.kind == "shape"})
    for row in store.design_rows():
        if row["kind"] == "shape" and row["status"] == "answered" and row["rater_id"] in done:
            c[row["item_id"]] += 1
    return c


def spread(counts: Counter) -> int:
    return max(counts.values()) - min(counts.values())


def test_survey_assignment_sequential_raters_stay_within_one(tmp_path):
    items = make_items(9, 2)
    shape_ids = {it.id for it in items if it.kind == "shape"}
    attention = {it.id for it in items if it.kind == "attention"}
    store = make_store(tmp_path / "s.sqlite", items, k=4)
    assert store.design_config() == {"items_per_rater": 4, "assignment_timeout_s": 3600.0}
    meta = store.meta()
    assert json.loads(meta["items_per_rater"]) == 4 and json.loads(meta["assignment_timeout_s"]) == 3600.0
    orders = {}
    for n in range(20):
        rater = store.new_rater(f"seq-{n:03d}")
        order = store.order(rater)
        assert len(order) == len(set(order)) == 4 + len(attention)
        assert set(order) >= attention and len(set(order) & shape_ids) == 4
        assert order[0] in shape_ids  # never an attention check first
        orders[rater] = order
        complete(store, rater)
        assert spread(finished_counts(store)) <= 1, (n, finished_counts(store))
    assert sum(finished_counts(store).values()) == 20 * 4
    # seeded: the same arrivals on a new database get the same design
    again = make_store(tmp_path / "again.sqlite", items, k=4)
    for rater in orders:
        again.new_rater(rater)
        assert again.order(rater) == orders[rater]
        complete(again, rater)


def test_survey_assignment_concurrent_arrivals_stay_within_one(tmp_path):
    """12 raters arrive at once, each through its own store (as separate servers would) on one file."""
    items = make_items(7, 1)
    make_store(tmp_path / "c.sqlite", items, k=3).dispose()
    url = f"sqlite:///{tmp_path / 'c.sqlite'}"
    names = [f"conc-{i:02d}" for i in range(12)]
    barrier = threading.Barrier(len(names))
    errors: list[str] = []

    def arrive(name: str) -> None:
        try:
            s = open_store(url)
            barrier.wait(timeout=30)
            s.new_rater(name)
            complete(s, name)
            s.dispose()
        except Exception as e:  # collected and asserted on below
            errors.append(f"{name}: {type(e).__name__}: {e}")

    threads = [threading.Thread(target=arrive, args=(n,)) for n in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    store = open_store(url)
    design = pd.DataFrame(store.design_rows())
    assert not design.duplicated(["rater_id", "item_id"]).any()
    assert (design.groupby("rater_id").size() == 4).all()  # 3 shape items + 1 attention check each
    counts = finished_counts(store)
    assert spread(counts) <= 1 and sum(counts.values()) == 12 * 3, counts


def test_survey_assignment_releases_an_idle_raters_unanswered_items(tmp_path, monkeypatch):
    clock = [datetime(2026, 3, 1, 12, 0, tzinfo=timezone.utc)]
    monkeypatch.setattr(storage, "now_iso", lambda: clock[0].isoformat(timespec="milliseconds"))
    items = make_items(4, 0)
    store = make_store(tmp_path / "t.sqlite", items, k=2, timeout_s=60)
    a = store.new_rater("idle-a")  # registers and leaves
    clock[0] += timedelta(seconds=50)
    b = store.new_rater("live-b")  # A still counts: B gets the other two
    assert set(store.order(b)).isdisjoint(store.order(a))
    clock[0] += timedelta(seconds=20)  # A idle for 70 s > 60 s; B active 20 s ago
    status = {(r["rater_id"], r["item_id"]): r["status"] for r in store.design_rows()}
    assert {status[a, i] for i in store.order(a)} == {"released"}
    assert {status[b, i] for i in store.order(b)} == {"pending"}
    c = store.new_rater("late-c")  # A's items no longer count: C gets exactly them
    assert set(store.order(c)) == set(store.order(a))
    # A may still come back and answer; that item counts again, and A is live again
    store.mark_shown(a, store.order(a)[0])
    store.answer_item(a, store.order(a)[0], {"prompt": 2, "quality": 2})
    status = {(r["rater_id"], r["item_id"]): r["status"] for r in store.design_rows()}
    assert status[a, store.order(a)[0]] == "answered" and status[a, store.order(a)[1]] == "pending"
    assert len(store.ratings_rows()) == 2


def test_survey_assignment_finished_and_answered_count_after_the_timeout(tmp_path, monkeypatch):
    clock = [datetime(2026, 3, 1, 12, 0, tzinfo=timezone.utc)]
    monkeypatch.setattr(storage, "now_iso", lambda: clock[0].isoformat(timespec="milliseconds"))
    store = make_store(tmp_path / "f.sqlite", make_items(4, 0), k=2, timeout_s=60)
    done = store.new_rater("done-1")
    complete(store, done)
    half = store.new_rater("half-1")
    store.answer_item(half, store.order(half)[0], {"prompt": 3, "quality": 3})
    clock[0] += timedelta(hours=5)
    status = {(r["rater_id"], r["item_id"]): r["status"] for r in store.design_rows()}
    assert [status[done, i] for i in store.order(done)] == ["answered", "answered"]
    assert [status[half, i] for i in store.order(half)] == ["answered", "released"]
    new = store.new_rater("next-1")  # counts: done's two =1, half's first =1, half's second released =0
    assert store.order(half)[1] in store.order(new)


def test_survey_assignment_full_design_when_k_absent_or_large(tmp_path):
    items = make_items(5, 2)
    ids = [it.id for it in items]
    attention = [it.id for it in items if it.kind == "attention"]
    for k, name in ((None, "none.sqlite"), (5, "k5.sqlite"), (50, "k50.sqlite")):
        store = make_store(tmp_path / name, items, k=k)
        r = store.new_rater("full-rater")
        assert store.order(r) == item_order(ids, SEED, r, attention=attention)
    old = open_store(f"sqlite:///{tmp_path / 'old.sqlite'}", create=True)
    old.load_items(items, bundle_seed=SEED)  # no bundle config at all: every item
    assert old.design_config() == {"items_per_rater": None, "assignment_timeout_s": 3600.0}
    assert len(old.order(old.new_rater("full-rater"))) == len(items)


def test_survey_assignment_refuses_a_bad_design(tmp_path):
    items = make_items(3, 0)
    for bad in ({"items_per_rater": 0}, {"items_per_rater": -2}, {"items_per_rater": "3"},
                {"items_per_rater": True}, {"assignment_timeout_s": 0}, {"assignment_timeout_s": "soon"},
                {"assignment_timeout_s": float("nan")}):
        store = open_store(f"sqlite:///{tmp_path / 'bad.sqlite'}", create=True)
        field = next(iter(bad))
        with pytest.raises(InputError, match=field):
            store.load_items(items, bundle_seed=SEED, bundle_config=bad)
        assert store.items() == []  # nothing loaded
        store.dispose()
    with pytest.raises(InputError, match="items_per_rater"):
        DesignConfig(items_per_rater=0).validate()
    store = make_store(tmp_path / "fixed.sqlite", items, k=2)
    assert store.load_items(items, bundle_seed=SEED, bundle_config={"items_per_rater": 2}) == 0  # the same: fine
    with pytest.raises(InputError, match="set up with items_per_rater=2.*this bundle says 1"):
        store.load_items(items, bundle_seed=SEED, bundle_config={"items_per_rater": 1})
    with pytest.raises(InputError, match="set up with items_per_rater=2.*None"):
        store.load_items(items, bundle_seed=SEED)


def test_survey_assignment_rules():
    rng = np.random.default_rng(0)
    ids = ["a", "b", "c", "d"]
    assert sorted(choose_items(ids, {"a": 2, "b": 1, "c": 0, "d": 1}, 2, rng))[0] == "c"
    assert choose_items(ids, {"a": 1, "b": 1, "c": 0, "d": 1}, 1, rng) == ["c"]
    counts = live_counts([("r1", "a"), ("r1", "b"), ("r2", "a"), ("r3", "c")], finished={"r2"},
                         last_active={"r1": "2026-01-01T00:00:00.000+00:00", "r3": "2026-01-02T00:00:00.000+00:00"},
                         answered={("r1", "a")}, cutoff="2026-01-01T12:00:00.000+00:00")
    assert counts == Counter({"a": 2, "c": 1})  # r1's unanswered b is released
    order = balanced_order(["s1", "s2", "s3"], ["att"], {}, 2, 1, "r")
    assert len(order) == 3 and order[0] != "att" and "att" in order
    assert balanced_order(["s1", "s2", "s3"], ["att"], {}, 2, 1, "r") == order  # seeded


def test_survey_assignment_locks_the_design_row_first(tmp_path):
    """On servers with row locks the choice is serialised by SELECT ... FOR UPDATE, issued first."""
    assert "FOR UPDATE" in str(design_lock_statement().compile(dialect=postgresql.dialect()))
    assert "FOR UPDATE" not in str(design_lock_statement().compile(dialect=sqlite.dialect()))
    store = make_store(tmp_path / "l.sqlite", make_items(4, 1), k=2)
    seen: list[str] = []
    event.listen(store.engine, "before_cursor_execute", lambda *a: seen.append(" ".join(a[2].split())))
    store.new_rater("lock-1")
    begin = seen.index("BEGIN IMMEDIATE")
    assert seen[begin + 1] == 'SELECT survey_meta.value FROM survey_meta WHERE survey_meta."key" = ?'
    assert any(s.startswith("INSERT INTO assignments") for s in seen[begin + 1:])


def test_survey_export_writes_the_design_beside_the_ratings(tmp_path, capsys):
    items = make_items(5, 1)
    store = make_store(tmp_path / "e.sqlite", items, k=2)
    r1, r2 = store.new_rater("exp-1"), store.new_rater("exp-2")
    complete(store, r1)
    store.answer_item(r2, store.order(r2)[0], {"prompt": 1, "quality": 1})
    out = tmp_path / "out" / "ratings.csv"
    assert main(["survey", "export", "--db", store.url, "--out", str(out)]) == 0
    design = pd.read_csv(tmp_path / "out" / "ratings.design.csv")
    assert list(design.columns) == list(DESIGN_COLUMNS) and len(design) == 2 * 3
    assert not design.duplicated(["rater_id", "item_id"]).any()
    assert set(design.loc[design["rater_id"] == r1, "status"]) == {"answered"}
    assert list(design.loc[design["rater_id"] == r2, "status"]) == ["answered", "pending", "pending"]
    meta = json.loads((tmp_path / "out" / "ratings.csv.meta.json").read_text())
    assert meta["design"] == "ratings.design.csv" and meta["design_rows"] == 6
    assert meta["design_config"] == {"items_per_rater": 2, "assignment_timeout_s": 3600.0}
    assert "ratings.design.csv" in capsys.readouterr().out
    assert not [p.name for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temp files left
