"""Shared pieces of the slow survey tests that drive a real server with a real browser.

- ``free_port``, ``wait_http``: a port for a server, and waiting until it answers.
- ``SurveyServer``: a ``sculpt survey serve`` subprocess (start, stop, ``kill9`` of the whole process
  tree, restart on the same database, CPU use of its process tree) and ``serving(...)`` around it.
- ``build_bundle_cli``, ``export_ratings``: ``sculpt survey build`` / ``export`` as a rater study would run them.
- ``launch_chromium``/``require_browser``: Debian's /usr/bin/chromium through Playwright (never downloaded);
  tests skip, saying why, without it.
- ``settle``: wait until Streamlit finished its script run and the page shows one of some texts.
- ``Rater``/``rate_survey``: an async rater who clicks through consent, instructions and every item,
  recording what it clicked, what the page confirmed, and the answer in flight; it can stop at a given
  step (to leave a session in that state) and resume from its link after a server restart.
- ``tree_cpu_seconds``, ``wait_idle``: how busy a server's process tree is, and waiting until it is idle.
"""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Sequence

import pytest

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--disable-quic", "--disable-dev-shm-usage"]
SCULPT = [sys.executable, "-m", "pipeline.cli.main"]
CONSENT_TEXT = "I have read the above and agree to take part."
THANKS_TEXT = "Thank you!"


# --- ports and HTTP -------------------------------------------------------------------------------
def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout_s: float = 60.0, *, proc: subprocess.Popen | None = None) -> None:
    """Wait until ``url`` answers 200 (fails early if ``proc`` exits first)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the server exited ({proc.returncode}) before {url} answered")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.3)
    raise AssertionError(f"{url} did not answer within {timeout_s:.0f} s")


# --- the CLI --------------------------------------------------------------------------------------
def build_bundle_cli(trials: Sequence[Path | str], out: Path, *args: str) -> Path:
    """``sculpt survey build TRIALS --out OUT ARGS`` (checked); returns ``out``."""
    r = subprocess.run([*SCULPT, "survey", "build", *map(str, trials), "--out", str(out), *args],
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, f"survey build failed: {r.stderr.strip()[-2000:]}"
    return out


def export_ratings(db: str, out: Path, *args: str):
    """``sculpt survey export --db DB --out OUT ARGS`` (checked); returns the CSV as a DataFrame."""
    import pandas as pd

    r = subprocess.run([*SCULPT, "survey", "export", "--db", db, "--out", str(out), *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"survey export failed: {r.stderr.strip()[-2000:]}"
    return pd.read_csv(out)


# --- the server -----------------------------------------------------------------------------------
@dataclass
class SurveyServer:
    """A ``sculpt survey serve BUNDLE --db DB`` subprocess on 127.0.0.1:``port`` (log appended to ``log_path``)."""

    bundle: Path
    db: str
    port: int
    log_path: Path
    env: dict[str, str] | None = None
    proc: subprocess.Popen | None = None
    starts: int = 0

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def url(self, query: str | dict | None = None) -> str:
        """The rater page, with ``query`` (a dict or an already encoded string) if given."""
        if not query:
            return f"{self.base_url}/"
        q = urllib.parse.urlencode(query) if isinstance(query, dict) else query.lstrip("?")
        return f"{self.base_url}/?{q}"

    def start(self, timeout_s: float = 120.0) -> None:
        """Start the server and wait until Streamlit answers its health check."""
        assert self.proc is None or self.proc.poll() is not None, "already running"
        env = dict(os.environ if self.env is None else self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        with open(self.log_path, "a") as log:
            log.write(f"\n--- start {self.starts + 1} ---\n")
            log.flush()
            self.proc = subprocess.Popen([*SCULPT, "survey", "serve", str(self.bundle), "--db", self.db,
                                          "--address", "127.0.0.1", "--port", str(self.port)],
                                         stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.starts += 1
        wait_http(f"{self.base_url}/_stcore/health", timeout_s, proc=self.proc)

    def pids(self) -> list[int]:
        """The server's process and all its descendants (the Streamlit child included)."""
        import psutil

        if self.proc is None or self.proc.poll() is not None:
            return []
        try:
            root = psutil.Process(self.proc.pid)
            return [root.pid, *(c.pid for c in root.children(recursive=True))]
        except psutil.NoSuchProcess:
            return []

    def kill9(self) -> None:
        """SIGKILL the server's whole process tree at once (no cleanup runs anywhere), and reap it."""
        for pid in reversed(self.pids()):  # children first, so none is re-parented before its signal
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc is not None:
            self.proc.wait(timeout=30)
        self._wait_port_free()

    def stop(self) -> None:
        """SIGTERM (the server forwards it to Streamlit), then SIGKILL what is left after 20 s."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            tree = self.pids()
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass
            import psutil

            for pid in tree:
                try:
                    p = psutil.Process(pid)
                    p.wait(timeout=10)
                except psutil.NoSuchProcess:
                    continue
                except psutil.TimeoutExpired:
                    p.kill()
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    def _wait_port_free(self, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with socket.socket() as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    s.bind(("127.0.0.1", self.port))
                    return
                except OSError:
                    time.sleep(0.2)

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


@contextmanager
def serving(bundle: Path, db: str, log_path: Path, *, port: int | None = None,
            env: dict[str, str] | None = None) -> Iterator[SurveyServer]:
    """A started ``SurveyServer``, stopped (its whole tree) on the way out, also on failure."""
    server = SurveyServer(bundle=Path(bundle), db=db, port=port or free_port(), log_path=Path(log_path), env=env)
    try:
        server.start()
        yield server
    finally:
        server.stop()


# --- CPU of a process tree ------------------------------------------------------------------------
def tree_cpu_seconds(pids: Sequence[int]) -> float:
    """User + system CPU seconds used so far by the processes ``pids`` (those still alive)."""
    import psutil

    total = 0.0
    for pid in pids:
        try:
            t = psutil.Process(pid).cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


@dataclass
class IdleResult:
    """What ``wait_idle`` saw: the CPU % (of one core) of the quietest window, and when it was reached."""

    idle: bool
    avg_pct: float  # mean CPU over the last window looked at
    waited_s: float  # seconds from the start until that window ended
    max_window_pct: float  # the busiest full window seen
    samples: list[tuple[float, float]] = field(default_factory=list)  # (seconds, cpu seconds)


def wait_idle(pids_fn: Callable[[], Sequence[int]], *, window_s: float = 15.0, limit_pct: float = 5.0,
              timeout_s: float = 60.0, step_s: float = 1.0) -> IdleResult:
    """Sample the tree's CPU every ``step_s``; done when a ``window_s`` window averages below ``limit_pct``.

    Gives up once the window would end later than ``timeout_s + window_s`` after the start.
    """
    t0 = time.monotonic()
    samples: list[tuple[float, float]] = []
    busiest = 0.0
    last = float("nan")
    while True:
        now = time.monotonic() - t0
        samples.append((now, tree_cpu_seconds(pids_fn())))
        old = [s for s in samples if s[0] <= now - window_s + 1e-6]
        if old:
            t_a, c_a = old[-1]
            last = 100.0 * (samples[-1][1] - c_a) / max(now - t_a, 1e-6)
            busiest = max(busiest, last)
            if last < limit_pct:
                return IdleResult(True, last, now, busiest, samples)
        if now >= timeout_s + window_s:
            return IdleResult(False, last, now, busiest, samples)
        time.sleep(step_s)


# --- the browser ----------------------------------------------------------------------------------
def require_browser():
    """``playwright.async_api`` when Chromium and Playwright are here; otherwise skip, saying why."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no {CHROMIUM}: install Debian's chromium package (apt-get install chromium)")
    return pytest.importorskip("playwright.async_api", reason="playwright for Python is not installed")


async def launch_chromium(playwright):
    """Headless Debian Chromium (never a downloaded browser)."""
    return await playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)


BROWSER_NAMES = ("chromium", "chrome", "headless_shell")


def browser_pids() -> list[int]:
    """Main Chromium processes started (through Playwright's driver) by this test process: no
    ``--type=`` (not a renderer, GPU or utility process) and not started by another Chromium."""
    import psutil

    out = []
    for p in psutil.Process().children(recursive=True):
        try:
            if p.name() in BROWSER_NAMES and not any(a.startswith("--type=") for a in p.cmdline()) \
                    and psutil.Process(p.ppid()).name() not in BROWSER_NAMES:
                out.append(p.pid)
        except psutil.NoSuchProcess:
            pass
    return out


def kill_browsers() -> int:
    """SIGKILL every Chromium this process started, helpers included; returns how many browsers that was."""
    import psutil

    mains = browser_pids()
    for p in psutil.Process().children(recursive=True):
        try:
            if p.name() in BROWSER_NAMES or "chrom" in p.name():
                p.kill()
        except psutil.NoSuchProcess:
            pass
    return len(mains)


SETTLE_JS = """([texts, quietMs]) => {
    const app = document.querySelector('.stApp');
    let hit = null;
    if (app && app.getAttribute('data-test-script-state') === 'notRunning'
            && document.querySelector('[data-stale="true"]') === null) {
        const body = document.body.innerText;
        if (!body.includes('Connection error')) {  // Streamlit's dialog while the server is away
            for (const t of texts) { if (body.includes(t)) { hit = t; break; } }
        }
    }
    // Between two runs (a st.rerun) the page can look finished for a moment: ask for it to stay so.
    const now = performance.now();
    if (hit === null || window.__settleHit !== hit) { window.__settleHit = hit; window.__settleSince = now; }
    return hit !== null && now - window.__settleSince >= quietMs ? hit : null;
}"""


async def settle(page, *texts: str, timeout_ms: float = 30_000, quiet_ms: float = 300) -> str:
    """Wait until Streamlit finished its run, nothing is stale, and the page shows one of ``texts``
    (unchanged for ``quiet_ms``); returns which text."""
    await page.evaluate("() => { window.__settleHit = null; }")
    handle = await page.wait_for_function(SETTLE_JS, arg=[list(texts), quiet_ms], timeout=timeout_ms, polling=100)
    return await handle.json_value()


# --- a rater --------------------------------------------------------------------------------------
STEPS = ("consent", "consented", "instructions", "begun", "item", "done")


@dataclass
class Rater:
    """One rater's record: what they clicked and what the page confirmed.

    ``clicked[(item_id, question)]`` holds the last value clicked before Next; ``confirmed`` the items
    whose Next was followed by the next page; ``in_flight`` the item whose Next was clicked but not
    yet confirmed (None when none); ``resumes`` how often the rater reopened their link.
    """

    name: str
    rater_id: str | None = None
    clicked: dict[tuple[str, str], int] = field(default_factory=dict)
    confirmed: list[str] = field(default_factory=list)
    in_flight: str | None = None
    resumes: int = 0
    shown: list[str] = field(default_factory=list)  # texts settled on, in order (for messages)


def default_values(rater: Rater, k: int, item) -> dict[str, int]:
    """The ratings a test rater gives: the attention check's value, else varied by rater and position."""
    if item.kind == "attention":
        return {"prompt": int(item.expected), "quality": int(item.expected)}
    h = sum(map(ord, rater.name))
    return {"prompt": (h + k) % 5 + 1, "quality": (h + 2 * k + 1) % 5 + 1}


async def _click_values(page, values: dict[str, int]) -> None:
    radios = page.locator('[data-testid="stRadio"]')
    n = await radios.count()
    assert n == len(values), f"{n} questions on the page, expected {len(values)}"
    for i, v in enumerate(values.values()):
        options = radios.nth(i).locator('[data-testid="stRadioOption"]')  # in scale order, 1 first
        await options.nth(v - 1).click()


def _rater_from_url(url: str) -> str | None:
    q = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)
    return q.get("rater", [None])[0]


async def rate_survey(page, server: SurveyServer, store, rater: Rater, *, query: str | dict | None = None,
                      stop_at: str | None = None, values: Callable = default_values,
                      timeout_ms: float = 60_000) -> str:
    """Click through the survey as ``rater``, from ``server.url(query)`` (or their link, once they have one).

    ``store`` (a SurveyStore on the server's database) tells which item the page shows, so the rater
    can answer an attention check and record ``clicked`` by item. ``stop_at``: return at that step
    without going on: 'consent' (consent page shown), 'consented' (Start clicked, no wait),
    'instructions' (instructions shown), 'begun' (Begin clicked, no wait), 'item' (first item shown).
    Returns the step reached ('done' when the thanks page shows).
    """
    assert stop_at is None or stop_at in STEPS, stop_at
    start = server.url({"rater": rater.rater_id}) if rater.rater_id else server.url(query)
    rater.in_flight = None  # (re)opening the link: the database, not the last click, says what comes next
    await page.goto(start)
    texts = (CONSENT_TEXT, "Instructions", "Shape ", THANKS_TEXT, "not valid")
    seen = await settle(page, *texts, timeout_ms=timeout_ms)
    while True:
        rater.shown.append(seen)
        if rater.in_flight is not None and seen in ("Shape ", THANKS_TEXT):
            rater.confirmed.append(rater.in_flight)  # the page moved on: that Next was taken
            rater.in_flight = None
        if seen == "not valid":
            raise AssertionError(f"{rater.name}: the page says the link is not valid ({page.url})")
        if seen == CONSENT_TEXT:
            if stop_at == "consent":
                return "consent"
            await page.get_by_text(CONSENT_TEXT).click()
            await page.get_by_role("button", name="Start the survey").click()
            if stop_at == "consented":
                return "consented"
            seen = await settle(page, "Instructions", "Shape ", timeout_ms=timeout_ms)
            continue
        rater.rater_id = rater.rater_id or _rater_from_url(page.url)
        if seen == "Instructions":
            if stop_at == "instructions":
                return "instructions"
            await page.get_by_role("button", name="Begin").click()
            if stop_at == "begun":
                return "begun"
            seen = await settle(page, "Shape ", timeout_ms=timeout_ms)
            continue
        if seen == THANKS_TEXT:
            return "done"
        # an item: which one the database says comes next for this rater
        assert rater.rater_id, f"{rater.name}: no rater id in {page.url}"
        nxt = await asyncio.to_thread(store.next_item, rater.rater_id)
        assert nxt is not None, f"{rater.name}: the page shows an item but the database has none left"
        done, total = await asyncio.to_thread(store.progress, rater.rater_id)
        body = await page.inner_text("body")
        assert f"Shape {done + 1} of {total}" in body, f"{rater.name}: page disagrees with the database ({done}/{total})"
        if stop_at == "item":
            return "item"
        await page.get_by_role("button", name="Next").wait_for(timeout=timeout_ms)
        await page.locator('[data-testid="stRadio"]').nth(1).wait_for(timeout=timeout_ms)
        item = nxt[1]
        vals = values(rater, done, item)
        await _click_values(page, vals)
        for q, v in vals.items():
            rater.clicked[(item.id, q)] = v
        rater.in_flight = item.id
        await page.get_by_role("button", name="Next").click()
        nxt_text = f"Shape {done + 2} of {total}" if done + 1 < total else THANKS_TEXT
        seen = await settle(page, nxt_text, timeout_ms=timeout_ms)
        seen = "Shape " if seen.startswith("Shape ") else seen


def lost_and_doubled(df, raters: Sequence[Rater], n_items: int) -> tuple[int, int, list[str]]:
    """Compare an export with what raters clicked: (lost answers, doubled answers, problems)."""
    problems = []
    keyed = df.groupby(["rater_id", "item_id", "question"]).size()
    doubled = int((keyed - 1).clip(lower=0).sum())
    got = {(r.rater_id, r.item_id, r.question): int(r.rating) for r in df.itertuples()}
    lost = 0
    for rater in raters:
        for (item_id, q), v in rater.clicked.items():
            have = got.get((rater.rater_id, item_id, q))
            if have is None:
                lost += 1
                problems.append(f"{rater.name} {item_id}/{q}: clicked {v}, not stored")
            elif have != v:
                problems.append(f"{rater.name} {item_id}/{q}: clicked {v}, stored {have}")
        n = int((df["rater_id"] == rater.rater_id).sum())
        if n != 2 * n_items:
            problems.append(f"{rater.name}: {n} rows, expected {2 * n_items}")
    return lost, doubled, problems
