"""A rater completes the survey in a real browser (headless Chromium from Debian, driven by Playwright).

Slow: starts `sculpt survey serve` on 127.0.0.1, clicks through consent, instructions and every
item, and finds the clicked answers in `sculpt survey export`. Needs /usr/bin/chromium (Debian's
`chromium` package) and `playwright` for Python; never downloads a browser. The server, browser and
rater helpers are in tests/helpers/survey_browser.py.
"""

from __future__ import annotations

import asyncio
import http.server
import os
import threading
from contextlib import contextmanager

import pytest

from survey_app.bundle import load_bundle
from survey_app.demo import make_demo_trials
from survey_app.storage import open_store
from survey_browser import (CONSENT_TEXT, THANKS_TEXT, Rater, build_bundle_cli, export_ratings, free_port,
                            launch_chromium, rate_survey, require_browser, serving, settle)

pytestmark = pytest.mark.slow


def test_survey_browser_rater_completes_survey(tmp_path):
    async_api = require_browser()
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "pyramid"), sources=("pipeline", "oracle"))
    bundle_dir = build_bundle_cli(trials, tmp_path / "bundle", "--seed", "3", "--attention-checks", "1")
    db = f"sqlite:///{tmp_path / 'survey.sqlite'}"
    n = len(load_bundle(bundle_dir).items)
    rater = Rater("solo")

    async def run(server):
        store = open_store(db)
        async with async_api.async_playwright() as p:
            browser = await launch_chromium(p)
            page = await browser.new_page(viewport={"width": 900, "height": 1100})
            assert await rate_survey(page, server, store, rater) == "done"
            await page.goto(server.url({"rater": rater.rater_id}))  # the same link later: still finished
            await settle(page, THANKS_TEXT)
            await browser.close()
        store.dispose()

    with serving(bundle_dir, db, tmp_path / "serve.log") as server:
        asyncio.run(run(server))
    df = export_ratings(db, tmp_path / "ratings.csv")
    assert len(df) == 2 * n and set(df["rater_id"]) == {rater.rater_id}
    got = {(r.item_id, r.question): r.rating for r in df.itertuples()}
    assert got == rater.clicked
    order = open_store(db).order(rater.rater_id)
    assert list(df.sort_values("position")["item_id"].drop_duplicates()) == order == rater.confirmed
    assert bool(df["rater_attention_passed"].all())


PROLIFIC_PID = "5f0c1e2d3b4a59687a6b7c8d"  # 24 hex characters, as Prolific's ids are
ADMIN_PASSWORD = "browser-test-admin"


@contextmanager
def completion_site():
    """A tiny HTTP server standing in for the platform's completion page; yields (port, paths requested)."""
    seen: list[str] = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (http.server's name)
            seen.append(self.path)
            body = b"<html><body><h1>Submission complete</h1></body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args):  # keep the test output quiet
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server.server_address[1], seen
    finally:
        server.shutdown()
        server.server_close()


async def _option_boxes(page) -> list[list[dict]]:
    """Bounding boxes of each question's five options, in scale order."""
    radios = page.locator('[data-testid="stRadio"]')
    out = []
    for q in range(await radios.count()):
        options = radios.nth(q).locator('[data-testid="stRadioOption"]')
        out.append([await options.nth(k).bounding_box() for k in range(await options.count())])
    return out


def test_survey_browser_prolific_link_to_completion(tmp_path):
    """A Prolific-style link: consent, every item, the end page shows the code and the browser ends up
    at the completion URL; the export carries the PROLIFIC_PID as rater id and the study/session ids.
    Also: at 375 px both scales put value k in the same column, and at 1300 px the admin page shows
    every per-rater column."""
    async_api = require_browser()
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "pyramid"), sources=("pipeline", "oracle"))
    db = f"sqlite:///{tmp_path / 'survey.sqlite'}"
    rater = Rater("prolific")
    found: dict = {}

    async def run(server, done_url):
        store = open_store(db)
        async with async_api.async_playwright() as p:
            browser = await launch_chromium(p)
            phone = await browser.new_page(viewport={"width": 375, "height": 812})
            query = {"PROLIFIC_PID": PROLIFIC_PID, "STUDY_ID": "study_42", "SESSION_ID": "sess-7"}
            await phone.goto(server.url(query))
            found["consent"] = await settle(phone, CONSENT_TEXT)
            assert await rate_survey(phone, server, store, rater, query=query, stop_at="item") == "item"
            found["boxes"] = await _option_boxes(phone)
            found["phone_width"] = await phone.evaluate("document.documentElement.clientWidth")
            assert await rate_survey(phone, server, store, rater) == "done"
            found["end_text"] = await phone.inner_text("body")
            await phone.wait_for_url(done_url, timeout=30_000)  # the end page's redirect
            found["final_url"] = phone.url
            admin = await browser.new_page(viewport={"width": 1300, "height": 900})
            await admin.goto(f"{server.base_url}/admin")
            await settle(admin, "Password")
            await admin.locator("input[type=password]").fill(ADMIN_PASSWORD)
            await admin.get_by_role("button", name="Log in").click()
            await settle(admin, "Per rater")
            grid = admin.locator('[data-testid="stDataFrame"]').first
            await grid.locator('[role="columnheader"]').first.wait_for(state="attached")
            found["admin_headers"] = [h.strip() for h in await grid.locator('[role="columnheader"]').all_inner_texts()]
            found["admin_box"] = await grid.bounding_box()
            found["admin_scroll"] = await grid.evaluate(
                "(el) => { const s = el.querySelector('.dvn-scroller'); return s ? [s.scrollWidth, s.clientWidth] : null }")
            await browser.close()
        store.dispose()

    with completion_site() as (site_port, site_seen):
        done_url = f"http://127.0.0.1:{site_port}/done?cc=ABC123"
        bundle_dir = build_bundle_cli(trials, tmp_path / "bundle", "--seed", "4", "--attention-checks", "1",
                                      "--platform", "prolific", "--completion-code", "ABC123",
                                      "--completion-url", done_url)
        n = len(load_bundle(bundle_dir).items)
        env = dict(os.environ, SURVEY_ADMIN_PASSWORD=ADMIN_PASSWORD)
        with serving(bundle_dir, db, tmp_path / "serve.log", env=env) as server:
            asyncio.run(run(server, done_url))
        assert "/done?cc=ABC123" in site_seen
    assert found["consent"] == CONSENT_TEXT
    assert rater.rater_id == PROLIFIC_PID
    assert "ABC123" in found["end_text"] and THANKS_TEXT in found["end_text"]
    assert found["final_url"] == done_url
    # phone width: value k of both questions in the same column, nothing past the right edge
    first, second = found["boxes"]
    assert len(first) == len(second) == 5
    for k, (a, b) in enumerate(zip(first, second), 1):
        assert abs(a["x"] - b["x"]) <= 3, f"value {k}: x {a['x']:.0f} vs {b['x']:.0f} at 375 px"
        assert max(a["x"] + a["width"], b["x"] + b["width"]) <= found["phone_width"] + 1
    # the export: the platform id as rater id, and the study and session ids
    df = export_ratings(db, tmp_path / "ratings.csv")
    assert len(df) == 2 * n and set(df["rater_id"]) == {PROLIFIC_PID}
    assert set(df["platform"]) == {"prolific"}
    assert set(df["study_id"]) == {"study_42"} and set(df["session_id"]) == {"sess-7"}
    assert {(r.item_id, r.question): r.rating for r in df.itertuples()} == rater.clicked
    # admin at 1300 px: every per-rater column, inside the viewport, no horizontal scrolling
    for col in ("rater_id", "platform", "answered", "assigned", "finished_at", "attention_passed", "withdrawn_at"):
        assert col in found["admin_headers"], (col, found["admin_headers"])
    box = found["admin_box"]
    assert box["x"] >= 0 and box["x"] + box["width"] <= 1300
    scroll_w, client_w = found["admin_scroll"]
    assert scroll_w <= client_w + 1, f"per-rater table cut off at 1300 px: {scroll_w} px wide in {client_w} px"
