"""A rater completes the survey in a real browser (headless Chromium from Debian, driven by Playwright).

Slow: starts `sculpt survey serve` on 127.0.0.1, clicks through consent, instructions and every
item, and finds the clicked answers in `sculpt survey export`. Needs /usr/bin/chromium (Debian's
`chromium` package) and `playwright` for Python; never downloads a browser.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pandas as pd
import pytest

from survey_app.bundle import load_bundle
from survey_app.demo import make_demo_trials
from survey_app.rater_view import _scale_label
from survey_app.storage import open_store

pytestmark = pytest.mark.slow

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic"]
SCULPT = [sys.executable, "-m", "pipeline.cli.main"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise AssertionError(f"{url} did not answer within {timeout_s:.0f} s")


def settle(page, text: str) -> None:
    """Wait until Streamlit's script run has finished and the page shows ``text`` (stale widgets gone)."""
    page.wait_for_function(
        """(text) => document.querySelector('.stApp')?.getAttribute('data-test-script-state') === 'notRunning'
                      && document.querySelector('[data-stale="true"]') === null
                      && document.body.innerText.includes(text)""", arg=text)


def test_survey_browser_rater_completes_survey(tmp_path):
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium package (apt-get install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright for Python is not installed")
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "pyramid"), sources=("pipeline", "oracle"))
    bundle_dir, db = tmp_path / "bundle", f"sqlite:///{tmp_path / 'survey.sqlite'}"
    subprocess.run([*SCULPT, "survey", "build", *map(str, trials), "--out", str(bundle_dir), "--seed", "3",
                    "--attention-checks", "1"], check=True, capture_output=True, timeout=120)
    bundle = load_bundle(bundle_dir)
    n = len(bundle.items)
    port = free_port()
    log = open(tmp_path / "serve.log", "w")
    server = subprocess.Popen([*SCULPT, "survey", "serve", str(bundle_dir), "--db", db, "--address", "127.0.0.1",
                               "--port", str(port)], stdout=log, stderr=subprocess.STDOUT)
    clicked: dict[tuple[str, str], int] = {}
    try:
        wait_http(f"http://127.0.0.1:{port}/")
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
            page = browser.new_page(viewport={"width": 900, "height": 1100})
            page.set_default_timeout(30_000)
            page.goto(f"http://127.0.0.1:{port}/")
            page.get_by_text("I have read the above and agree to take part.").click()
            page.get_by_role("button", name="Start the survey").click()
            settle(page, "Instructions")
            page.get_by_role("button", name="Begin").click()
            rater = page.url.split("rater=")[1]
            order = open_store(db).order(rater)
            for k, item_id in enumerate(order):
                settle(page, f"Shape {k + 1} of {n}")
                item = bundle.item(item_id)
                values = {"prompt": k % 5 + 1, "quality": (k + 2) % 5 + 1}
                if item.kind == "attention":
                    values = {"prompt": item.expected, "quality": item.expected}
                radios = page.locator('[data-testid="stRadio"]')
                for i, (q, v) in enumerate(values.items()):
                    radios.nth(i).get_by_text(_scale_label(q)(v), exact=True).click()
                    clicked[(item_id, q)] = v
                page.get_by_role("button", name="Next").click()
            settle(page, "Thank you!")
            page.goto(f"http://127.0.0.1:{port}/?rater={rater}")  # the same link later: still finished
            settle(page, "Thank you!")
            browser.close()
    finally:
        server.terminate()
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait(timeout=10)
        log.close()
    out = tmp_path / "ratings.csv"
    subprocess.run([*SCULPT, "survey", "export", "--db", db, "--out", str(out)], check=True, capture_output=True,
                   timeout=60)
    df = pd.read_csv(out)
    assert len(df) == 2 * n and set(df["rater_id"]) == {rater}
    got = {(r.item_id, r.question): r.rating for r in df.itertuples()}
    assert got == clicked
    assert list(df.sort_values("position")["item_id"].drop_duplicates()) == order
    assert bool(df["rater_attention_passed"].all())
