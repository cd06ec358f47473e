"""`sculpt world presets` and `sculpt world demo` (the demo is slow: it renders and perceives every step)."""

import json

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.trial import TrialReader


def test_world_presets_lists_and_prints(capsys):
    assert main(["world", "presets"]) == 0
    out = capsys.readouterr().out
    assert "ci" in out and "default" in out and "fine" in out
    assert main(["world", "presets", "ci"]) == 0
    assert json.loads(capsys.readouterr().out)["grid_n"] == 32


def test_world_demo_refuses_unknown_preset(tmp_path, capsys):
    assert main(["world", "demo", "--out", str(tmp_path / "t"), "--preset", "nope"]) == 2
    assert "Available" in capsys.readouterr().err
    assert not (tmp_path / "t").exists()


@pytest.mark.slow  # about 30 s at ci: 9 steps, each observed, perceived and rendered
def test_world_demo_writes_a_complete_trial(tmp_path):
    out = tmp_path / "demo"
    assert main(["world", "demo", "--out", str(out), "--preset", "ci", "--seed", "1"]) == 0
    trial = TrialReader(out)
    assert trial.status == "done"
    steps = trial.steps()
    assert len(steps) == 9
    assert [s.action["kind"] for s in steps] == ["place"] * 6 + ["grasp"] * 2 + ["press"]
    for s in steps:
        assert {("top", 224), ("iso", 224), ("iso", 512)} <= set(s.images)
        pts, cols = s.cloud()
        assert pts.shape[1] == 3 and cols is not None and len(pts) > 1000
    assert "clusters" in steps[-1].clusters()
    assert trial.meta["config"]["world"]["name"] == "ci"
    kinds = [e["kind"] for e in trial.events()]
    assert kinds.count("step") == 9 and "final" in kinds
    assert np.isfinite(trial.final_cloud()[0]).all()


@pytest.mark.slow  # two short demo runs at ci, each step rendered and perceived
def test_world_demo_resumes_a_cut_short_trial_identically(tmp_path, monkeypatch):
    import shutil

    from pipeline.cli import world_cmd

    monkeypatch.setattr(world_cmd, "DEMO_CELLS", [(2, 2, 0), (3, 2, 0)])
    monkeypatch.setattr(world_cmd, "DEMO_GRASPS", [{"x": 0.0075, "y": 0.0, "z": 0.01, "rz": 0.0, "d": 0.012}])
    monkeypatch.setattr(world_cmd, "VIEWS", [("top", 64)])
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main(["world", "demo", "--out", str(full), "--preset", "ci", "--seed", "3"]) == 0
    shutil.copytree(full, cut)
    for later in ("0002", "0003"):  # as if killed during the grasp step: it and the press after it not there
        shutil.rmtree(cut / "steps" / later)
    shutil.rmtree(cut / "final")
    (cut / "steps" / "0001" / ".complete").unlink()  # and step 1 cut short: it is redone
    assert main(["world", "demo", "--out", str(cut), "--resume"]) == 0
    a, b = TrialReader(full), TrialReader(cut)
    assert b.status == "done" and [s.index for s in b.steps()] == [0, 1, 2, 3]  # two balls, the grasp, the press
    for sa, sb in zip(a.steps(), b.steps()):
        np.testing.assert_array_equal(sa.cloud()[0], sb.cloud()[0])  # replayed bit for bit, camera noise too
    np.testing.assert_array_equal(a.final_cloud()[0], b.final_cloud()[0])
    assert main(["world", "demo", "--out", str(cut), "--resume"]) == 0  # complete: nothing to do
