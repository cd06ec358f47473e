"""`sculpt survey build|export|status` through the real entry point (serve is in the browser test)."""

from __future__ import annotations

import pandas as pd

from pipeline.cli.main import main
from survey_app.bundle import load_bundle
from survey_app.demo import make_demo_trial, make_demo_trials
from survey_app.storage import RATING_COLUMNS, open_store


def test_survey_cli_build_export_status(tmp_path, capsys):
    trials = make_demo_trials(tmp_path / "trials", shapes=("X", "line"), sources=("pipeline", "oracle"))
    out = tmp_path / "bundle"
    rc = main(["survey", "build", *map(str, trials), "--out", str(out), "--seed", "4", "--attention-checks", "1"])
    assert rc == 0 and "5 items (1 attention checks)" in capsys.readouterr().out
    bundle = load_bundle(out)
    db = f"sqlite:///{tmp_path / 's.sqlite'}"
    store = open_store(db, create=True)
    store.load_items(bundle.items, bundle_seed=bundle.seed)
    assert main(["survey", "export", "--db", db, "--out", str(tmp_path / "empty.csv")]) == 0
    assert (tmp_path / "empty.csv").read_text().splitlines()[0].startswith("rater_id,item_id,question,rating")
    rater = store.new_rater("cli-rater")
    for item in store.order(rater)[:3]:
        store.answer_item(rater, item, {"prompt": 4, "quality": 2})
    capsys.readouterr()
    assert main(["survey", "export", "--db", db, "--out", str(tmp_path / "r.csv")]) == 0
    df = pd.read_csv(tmp_path / "r.csv")
    assert list(df.columns) == list(RATING_COLUMNS) and len(df) == 6
    assert (tmp_path / "r.csv.meta.json").exists()
    assert main(["survey", "status", "--db", db, "--items"]) == 0
    text = capsys.readouterr().out
    assert "cli-rater" in text and "3/5" in text and "Per item" in text


def test_survey_cli_bad_input_exits_2(tmp_path, capsys):
    t = make_demo_trial(tmp_path / "only224", "X", px=(224,))
    assert main(["survey", "build", str(t), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "only224" in err and "512 px" in err and len(err.strip().splitlines()) == 1
    assert main(["survey", "export", "--db", f"sqlite:///{tmp_path / 'none.sqlite'}", "--out", "x.csv"]) == 2
    assert "no such database file" in capsys.readouterr().err
    assert not (tmp_path / "none.sqlite").exists()
    assert main(["survey", "serve", str(tmp_path / "nobundle"), "--db", "sqlite:///x.sqlite"]) == 2
    assert "not a survey bundle" in capsys.readouterr().err


def test_survey_cli_serve_command_line():
    from survey_app.cli import streamlit_command
    from survey_app.settings import load_settings

    cmd = streamlit_command("/b", "sqlite:////tmp/s.sqlite", "127.0.0.1", 8765)
    assert cmd[1:4] == ["-m", "streamlit", "run"] and cmd[4].endswith("survey_app/app.py")
    flags = dict(zip(cmd[5:cmd.index("--"):2], cmd[6:cmd.index("--"):2]))
    assert flags == {"--server.address": "127.0.0.1", "--server.port": "8765", "--server.headless": "true",
                     "--browser.gatherUsageStats": "false", "--server.fileWatcherType": "none",
                     "--client.toolbarMode": "minimal", "--client.showErrorDetails": "none"}
    app_args = cmd[cmd.index("--") + 1:]
    assert load_settings(app_args).db == "sqlite:////tmp/s.sqlite" and load_settings(app_args).bundle == "/b"
    assert "--db" not in streamlit_command("/b", None, "127.0.0.1", 8765)  # a secret URL goes by SURVEY_DB


# --- `serve`'s bad inputs: exit 2 and one line, before Streamlit starts (issue 19) -----------------

import os  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def small_bundle(tmp_path_factory):
    from survey_app.bundle import BuildConfig, build_bundle

    root = tmp_path_factory.mktemp("serve-errors")
    trials = make_demo_trials(root / "trials", shapes=("X",), sources=("pipeline",))
    return build_bundle(trials, root / "bundle", BuildConfig(seed=1)).root


def serve(bundle, *args, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    """`sculpt survey serve` in a subprocess (what a user runs); it must fail before Streamlit starts."""
    full = {k: v for k, v in os.environ.items() if k != "SURVEY_ADMIN_PASSWORD"}
    full.update(env or {})
    return subprocess.run([sys.executable, "-m", "pipeline.cli.main", "survey", "serve", str(bundle), *args],
                          cwd=REPO, env=full, capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(p: subprocess.CompletedProcess, *words: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "Traceback" not in p.stderr + p.stdout
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert "serving on" not in p.stdout


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_survey_serve_database_that_cannot_be_made_exits_2(small_bundle, tmp_path):
    p = serve(small_bundle, "--db", "sqlite:////proc/nope/survey.sqlite", "--port", str(free_port()))
    assert_one_line_error(p, "db", "/proc/nope/survey.sqlite")
    (tmp_path / "afile").write_text("x")
    p = serve(small_bundle, "--db", f"sqlite:///{tmp_path / 'afile' / 's.sqlite'}", "--port", str(free_port()))
    assert_one_line_error(p, "db", "afile")


def test_survey_serve_text_file_as_database_exits_2(small_bundle, tmp_path):
    text = tmp_path / "notes.sqlite"
    text.write_text("these are my notes, not a database\n" * 50)
    p = serve(small_bundle, "--db", str(text), "--port", str(free_port()))
    assert_one_line_error(p, "db", "notes.sqlite", "not a database")
    assert text.read_text().startswith("these are my notes")  # left as it was


def test_survey_serve_port_in_use_exits_2(small_bundle, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = serve(small_bundle, "--db", str(tmp_path / "s.sqlite"), "--address", "127.0.0.1", "--port", str(port))
    assert_one_line_error(p, "port", str(port))
    assert not (tmp_path / "s.sqlite").exists()  # checked before anything is created


def test_survey_serve_blank_admin_password_exits_2(small_bundle, tmp_path):
    for blank in (" ", "\t "):
        p = serve(small_bundle, "--db", str(tmp_path / "s.sqlite"), "--port", str(free_port()),
                  env={"SURVEY_ADMIN_PASSWORD": blank})
        assert_one_line_error(p, "SURVEY_ADMIN_PASSWORD", "blank")


def _serve_and_wait(bundle, tmp_path):
    """A running `sculpt survey serve` (its output piped here) and its Streamlit child."""
    import time
    import urllib.request

    psutil = pytest.importorskip("psutil")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k != "SURVEY_ADMIN_PASSWORD"}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli.main", "survey", "serve", str(bundle), "--db",
                             str(tmp_path / "s.sqlite"), "--port", str(port)], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2):
                break
        except OSError:
            time.sleep(0.5)
    children = psutil.Process(proc.pid).children(recursive=True)
    assert children, "no Streamlit child"
    return proc, children


@pytest.mark.slow
def test_survey_serve_stops_its_server_even_when_its_output_is_gone(small_bundle, tmp_path):
    """A Streamlit whose stdout pipe is closed cannot stop on SIGTERM (its handler's print fails):
    `serve` kills it after a grace period, and kills it at once if `serve` itself is killed."""
    import signal

    proc, children = _serve_and_wait(small_bundle, tmp_path)
    proc.stdout.close()
    proc.stderr.close()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 0
    for c in children:
        c.wait(timeout=30)  # gone (psutil raises TimeoutExpired otherwise)
    proc, children = _serve_and_wait(small_bundle, tmp_path / "again")
    proc.stdout.close()
    proc.stderr.close()
    proc.kill()  # kill -9 of `sculpt survey serve`: its server must not run on orphaned
    proc.wait(timeout=30)
    for c in children:
        c.wait(timeout=30)
