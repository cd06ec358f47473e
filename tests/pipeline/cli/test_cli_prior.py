"""The template library from the command line: a prompt it has no shape for is refused with exit 2 and one
line naming the nearest; --nearest plans it anyway and plan.json says so; `sculpt prior list`."""

from __future__ import annotations

import json

from pipeline.cli.main import main
from pipeline.prior.shapes import TEMPLATES


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("Loading weights", "\r"))]
    lines = [ln for ln in lines if "Loading weights" not in ln]
    assert len(lines) == 1, lines
    return lines[0]


def test_a_prompt_with_no_shape_is_refused_naming_the_nearest(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--prompt", "a giraffe", "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "a giraffe" in line and "nearest: cat" in line and "--nearest" in line and "--llm" in line
    assert not out.exists()


def test_nearest_plans_it_and_the_plan_records_the_choice(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--prompt", "a giraffe", "--nearest", "--out", str(out)]) == 0
    match = json.loads(out.read_text())["prior"]["match"]
    assert match["accepted"] == "nearest" and match["template"] == "cat" and match["score"] < match["threshold"]


def test_a_named_shape_is_recorded_as_an_exact_match(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--prompt", "a tall line", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["prior"]["match"] == {
        "template": "line", "score": 1.0, "threshold": 0.63, "accepted": "exact"}


def test_a_trial_for_a_refused_prompt_writes_nothing(tmp_path, capsys):
    trial = tmp_path / "trial"
    assert main(["run", "--prompt", "a guitar", "--out", str(trial), "--preset", "ci"]) == 2
    assert "--nearest" in _one_line(capsys.readouterr().err)
    assert not trial.exists() or not any(trial.iterdir())


def test_prior_list_names_every_template(capsys):
    assert main(["prior", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(TEMPLATES) >= 22 + 33 + 32  # the first 22, 33 glyphs, 32+ objects
    assert any(ln.startswith("dog (puppy") for ln in lines)


def test_a_batch_with_one_refused_prompt_stops_before_any_trial(tmp_path, capsys):
    out = tmp_path / "batch"
    rc = main(["trials", "--prompt", "X", "--prompt", "a guitar", "--seeds", "0", "--sources", "oracle",
               "--out", str(out), "--no-progress"])
    assert rc == 2 and "'a guitar'" in _one_line(capsys.readouterr().err)
    assert not out.exists() or not any(out.iterdir())


def test_the_oracle_with_a_goal_file_needs_no_template(tmp_path):
    import numpy as np

    from pipeline.runner.config import TrialConfig
    from pipeline.runner.trial import needs_template

    goal = tmp_path / "scan.npy"
    np.save(goal, np.array([[0.0, 0.0, 0.01], [0.01, 0.0, 0.01], [0.0, 0.01, 0.01]], np.float32))
    assert not needs_template(TrialConfig(prompt="my scan of a giraffe", source="oracle", goal_file=str(goal)))
    assert needs_template(TrialConfig(prompt="X", source="oracle"))
    assert needs_template(TrialConfig(prompt="X", source="pipeline", llm="rule"))
    assert not needs_template(TrialConfig(prompt="X", source="pipeline", llm="replay"))


def test_the_sheet_draws_the_named_templates_and_refuses_unknown_ones(tmp_path, capsys):
    png = tmp_path / "sheet.png"
    assert main(["prior", "sheet", "--out", str(png), "--only", "house,letter_a"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from matplotlib.image import imread

    img = imread(png)
    assert img.shape[0] > img.shape[1] // 8 and (img[..., :3] < 0.9).any()  # something was drawn
    assert main(["prior", "sheet", "--out", str(png), "--only", "house,hovse"]) == 2
    assert "hovse" in capsys.readouterr().err
