"""The survey under load, through real Chromium against a real `sculpt survey serve` (slow).

- 25 raters arrive together (one browser, 25 contexts, driven concurrently with asyncio) and each
  clicks through every item: no answer lost, none doubled, on SQLite and on PostgreSQL.
- The server is killed with SIGKILL mid-survey and restarted on the same database; raters continue
  from their link: at most each rater's answer in flight is lost, none is doubled, and in the end
  every rater has exactly their clicked answers.
- Browsers that vanish (contexts closed, the browser SIGKILLed) on the consent page, right after
  consent, on the instructions page, right after Begin, or mid-item leave a server that goes idle:
  its process tree (children included) averages below 5% of a core over 15 s within about 60 s.

Needs /usr/bin/chromium, Playwright for Python and psutil; the PostgreSQL cases also need PostgreSQL
binaries (installed with apt-get as root when missing) and psycopg; each skips, saying why, without.
"""

from __future__ import annotations

import asyncio
import time

import pytest

from postgres_server import postgres_url  # noqa: F401  (fixture)
from survey_app.bundle import load_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import open_store
from survey_browser import (Rater, SurveyServer, build_bundle_cli, export_ratings, free_port, kill_browsers,
                            launch_chromium, lost_and_doubled, rate_survey, require_browser, serving, wait_idle)

pytestmark = pytest.mark.slow

N_RATERS = 25
STEP_TIMEOUT_MS = 180_000  # one page step with 25 browsers and the server sharing a few cores


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """A fresh survey database URL: a SQLite file, or a database on a throwaway PostgreSQL server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'survey.sqlite'}"
    return request.getfixturevalue("postgres_url")


@pytest.fixture
def bundle(tmp_path):
    """A small bundle: 3 shapes x 2 sources and one attention check (7 items)."""
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "pyramid", "line"), sources=("pipeline", "oracle"))
    return build_bundle_cli(trials, tmp_path / "bundle", "--seed", "5", "--attention-checks", "1")


def _has_psutil() -> bool:
    try:
        import psutil  # noqa: F401
    except ImportError:
        return False
    return True


def _need_psutil():
    return pytest.importorskip("psutil", reason="psutil is not installed (pip install -e '.[dev]')")


async def _contexts(browser, n: int):
    out = []
    for _ in range(n):
        ctx = await browser.new_context(viewport={"width": 900, "height": 1000})
        ctx.set_default_timeout(STEP_TIMEOUT_MS)
        out.append((ctx, await ctx.new_page()))
    return out


def test_survey_load_25_raters_together(bundle, db_url, tmp_path):
    """25 raters at once: every clicked answer stored exactly once (rows = 2 x items per rater)."""
    async_api = require_browser()
    n = len(load_bundle(bundle).items)
    raters = [Rater(f"r{i:02d}") for i in range(N_RATERS)]
    t0 = time.monotonic()

    async def run(server):
        store = open_store(db_url)
        async with async_api.async_playwright() as p:
            browser = await launch_chromium(p)
            pages = await _contexts(browser, N_RATERS)
            results = await asyncio.gather(*(rate_survey(page, server, store, r, timeout_ms=STEP_TIMEOUT_MS)
                                             for r, (_, page) in zip(raters, pages)))
            await browser.close()
        store.dispose()
        return results

    with serving(bundle, db_url, tmp_path / "serve.log") as server:
        results = asyncio.run(run(server))
        wall = time.monotonic() - t0
        idle = wait_idle(server.pids, window_s=15, limit_pct=5.0, timeout_s=60) if _has_psutil() else None
    assert results == ["done"] * N_RATERS
    df = export_ratings(db_url, tmp_path / "ratings.csv")
    lost, doubled, problems = lost_and_doubled(df, raters, n)
    print(f"\n25 raters x {n} items on {db_url.split(':')[0]}: {len(df)} rows of {2 * n * N_RATERS}, "
          f"lost {lost}, doubled {doubled}, {wall:.0f} s; then the server at "
          f"{'-' if idle is None else f'{idle.avg_pct:.1f}% CPU over 15 s after {idle.waited_s:.0f} s'}")
    assert (lost, doubled, problems) == (0, 0, [])
    assert len(df) == 2 * n * N_RATERS
    assert len({r.rater_id for r in raters}) == N_RATERS
    assert idle is None or idle.idle, f"server at {idle.avg_pct:.1f}% CPU {idle.waited_s:.0f} s after its raters left"


def test_survey_load_kill9_mid_survey(bundle, db_url, tmp_path):
    """SIGKILL the server mid-survey, restart it on the same database, raters go on from their link."""
    async_api = require_browser()
    _need_psutil()
    n_raters = 10
    n = len(load_bundle(bundle).items)
    raters = [Rater(f"k{i:02d}") for i in range(n_raters)]
    snapshot: dict = {}
    t0 = time.monotonic()

    async def run(server: SurveyServer):
        store = open_store(db_url)
        async with async_api.async_playwright() as p:
            browser = await launch_chromium(p)
            pages = [pg for _, pg in await _contexts(browser, n_raters)]

            def start(i):
                return asyncio.create_task(rate_survey(pages[i], server, store, raters[i], timeout_ms=STEP_TIMEOUT_MS))

            tasks = {i: start(i) for i in range(n_raters)}
            target = n_raters * n // 2  # items fully answered, all raters together, at which to kill
            while sum(store.progress(r.rater_id)[0] for r in raters if r.rater_id) < target and \
                    not all(t.done() for t in tasks.values()):
                await asyncio.sleep(0.2)
            await asyncio.to_thread(server.kill9)
            for t in tasks.values():
                t.cancel()
            await asyncio.gather(*tasks.values(), return_exceptions=True)
            # what the database holds right after the kill, against what the pages had confirmed
            stored = {r.name: {i for i, q in _stored_items(store, r.rater_id)} for r in raters if r.rater_id}
            snapshot.update(
                lost_confirmed=sum(len(set(r.confirmed) - stored.get(r.name, set())) for r in raters),
                in_flight_lost=sum(1 for r in raters if r.in_flight and r.in_flight not in stored.get(r.name, set())),
                in_flight=sum(1 for r in raters if r.in_flight),
                answered_at_kill=sum(len(v) for v in stored.values()),
            )
            await asyncio.to_thread(server.start)
            for r in raters:
                r.resumes += 1
            results = await asyncio.gather(*(rate_survey(pages[i], server, store, raters[i],
                                                         timeout_ms=STEP_TIMEOUT_MS) for i in range(n_raters)))
            await browser.close()
        store.dispose()
        return results

    server = SurveyServer(bundle=bundle, db=db_url, port=free_port(), log_path=tmp_path / "serve.log")
    try:
        server.start()
        results = asyncio.run(run(server))
    finally:
        server.stop()
    wall = time.monotonic() - t0
    df = export_ratings(db_url, tmp_path / "ratings.csv")
    lost, doubled, problems = lost_and_doubled(df, raters, n)
    print(f"\nkill -9 with {n_raters} raters x {n} items on {db_url.split(':')[0]}: {snapshot}; "
          f"final rows {len(df)} of {2 * n * n_raters}, lost {lost}, doubled {doubled}, {wall:.0f} s")
    assert results == ["done"] * n_raters
    assert snapshot["lost_confirmed"] == 0, snapshot  # nothing a page had moved past is gone
    assert snapshot["in_flight_lost"] <= snapshot["in_flight"] <= n_raters
    assert 0 < snapshot["answered_at_kill"] < n_raters * n, "the kill did not land mid-survey"
    assert (lost, doubled, problems) == (0, 0, [])
    assert len(df) == 2 * n * n_raters


def _stored_items(store, rater_id):
    """(item_id, n_questions) of the items this rater answered fully."""
    from survey_app.storage import answers_t
    from sqlalchemy import func, select

    with store.engine.connect() as conn:
        rows = conn.execute(select(answers_t.c.item_id, func.count()).where(answers_t.c.rater_id == rater_id)
                            .group_by(answers_t.c.item_id)).all()
    return [(i, c) for i, c in rows if c >= 2]


# The states a rater's browser can vanish in, and how: its context closed the moment the step is reached
# ("now": right after the click, while the server is still answering it), its context closed once
# every rater is in place ("close"), or the whole browser SIGKILLed at the end ("kill").
LEAVE_AT = ("consent", "consented", "instructions", "begun", "item")
HOW = ("now", "close", "kill")


def test_survey_load_server_idle_after_browsers_vanish(bundle, tmp_path):
    """Sessions left without a browser, in every state of the flow, leave the server idle (SQLite)."""
    async_api = require_browser()
    _need_psutil()
    db = f"sqlite:///{tmp_path / 'survey.sqlite'}"
    plan = [(f"v{i:02d}", at, how) for i, (how, at) in enumerate((h, a) for h in HOW for a in LEAVE_AT)]
    raters = [Rater(name) for name, _, _ in plan]

    async def leave(ctx, page, server, store, rater, at, how):
        reached = await rate_survey(page, server, store, rater, stop_at=at, timeout_ms=STEP_TIMEOUT_MS)
        if how == "now":
            await ctx.close()
        return reached

    async def run(server):
        store = open_store(db)
        async with async_api.async_playwright() as p:
            browser = await launch_chromium(p)
            ctxs = await _contexts(browser, len(plan))
            reached = await asyncio.gather(*(leave(ctx, page, server, store, r, at, how)
                                             for r, (ctx, page), (_, at, how) in zip(raters, ctxs, plan)))
            for (ctx, _), (_, _, how) in zip(ctxs, plan):
                if how == "close":
                    await ctx.close()
            killed = kill_browsers()
            try:
                await browser.close()
            except Exception:  # noqa: BLE001 - the browser was just killed
                pass
        store.dispose()
        return reached, killed

    with serving(bundle, db, tmp_path / "serve.log") as server:
        reached, killed = asyncio.run(run(server))
        res = wait_idle(server.pids, window_s=15, limit_pct=5.0, timeout_s=60)
        alive = server.proc.poll() is None
    print(f"\n{len(plan)} sessions left at {sorted(set(reached))} ({killed} browser killed): server tree at "
          f"{res.avg_pct:.1f}% CPU over 15 s, {res.waited_s:.0f} s after the browsers went "
          f"(busiest 15 s window {res.max_window_pct:.1f}%)")
    assert reached == [at for _, at, _ in plan]
    assert killed >= 1 and alive
    assert res.idle, f"server still at {res.avg_pct:.1f}% CPU {res.waited_s:.0f} s after its browsers went"
