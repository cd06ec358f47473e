"""Servers started at the same moment on a new SQLite file: every one opens it, the items load once.

Before the fix about half the starts failed with "database is locked": ``PRAGMA journal_mode = WAL``
and the schema creation (read table list, then CREATE TABLE, in a deferred transaction) take locks
for which SQLite does not wait on its busy handler (a lock upgrade that could deadlock fails at
once). The first-time setup now runs under a file lock on ``<db>.lock`` inside an IMMEDIATE
transaction.
"""

from __future__ import annotations

import multiprocessing as mp
import sqlite3
import sys
import traceback

import pytest

from survey_app.bundle import BuildConfig, build_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import open_store

N_PROCS = 6
ROUNDS = 4

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork start method (Linux)")


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    root = tmp_path_factory.mktemp("survey-start")
    trials = make_demo_trials(root / "trials", shapes=("X", "line"), sources=("pipeline", "oracle"))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=5, attention_checks=1))


def _start(url, items, seed, barrier, results, k):
    """What `sculpt survey serve` and the app do first: open with create=True, then load the items."""
    try:
        barrier.wait(timeout=60)
        store = open_store(url, create=True)
        added = store.load_items(items, bundle_seed=seed, bundle_config={"seed": seed})
        store.dispose()
        results.put((k, "ok", added))
    except BaseException as e:  # reported to the parent, which asserts on it
        results.put((k, "error", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}"))


def test_survey_sqlite_simultaneous_starts_on_a_new_file(bundle, tmp_path):
    ctx = mp.get_context("fork")
    failures = []
    for rnd in range(ROUNDS):
        path = tmp_path / f"round{rnd}" / "survey.sqlite"  # a new file (and folder) each round
        url = f"sqlite:///{path}"
        barrier, results = ctx.Barrier(N_PROCS), ctx.Queue()
        procs = [ctx.Process(target=_start, args=(url, bundle.items, bundle.seed, barrier, results, k))
                 for k in range(N_PROCS)]
        for p in procs:
            p.start()
        got = [results.get(timeout=120) for _ in procs]
        for p in procs:
            p.join(timeout=60)
        failures += [f"round {rnd}, process {k}: {msg}" for k, status, msg in got if status != "ok"]
        added = sorted(msg for _, status, msg in got if status == "ok")
        if len(added) == N_PROCS:
            assert added == [0] * (N_PROCS - 1) + [len(bundle.items)]  # loaded exactly once
        con = sqlite3.connect(path)
        try:
            assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
            assert con.execute("SELECT count(*) FROM items").fetchone()[0] == len(bundle.items)
        finally:
            con.close()
    assert not failures, "\n".join(failures)
