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
                     "--client.toolbarMode": "minimal"}
    app_args = cmd[cmd.index("--") + 1:]
    assert load_settings(app_args).db == "sqlite:////tmp/s.sqlite" and load_settings(app_args).bundle == "/b"
    assert "--db" not in streamlit_command("/b", None, "127.0.0.1", 8765)  # a secret URL goes by SURVEY_DB
