"""`sculpt import`: a small simulated trial exported as recorded captures comes back as a trial.

The export is what a capture rig would hand over: one folder per step (names sorted as numbers),
the cloud as capture.ply (one as .pcd), the camera images, the action where it was logged, a final/.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli.main import main
from pipeline.common.io import read_json, read_ply
from pipeline.runner import TrialConfig
from pipeline.runner.importer import ImportConfig, import_captures
from pipeline.runner.trial import run_trial
from pipeline.trial import TrialReader

NAMES = ["take8", "take9", "take10", "take11"]  # 'take10' sorts after 'take9'


@pytest.fixture(scope="module")
def sim_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "line"
    run_trial(TrialConfig(prompt="line", preset="ci", source="oracle", max_refine_steps=0), out)
    return out


def _export(trial: Path, dest: Path, *, final: bool = True, pcd_step: int | None = 1) -> Path:
    import open3d as o3d

    r = TrialReader(trial)
    for step, name in zip(r.steps(), NAMES):
        d = dest / name
        d.mkdir(parents=True)
        pts, cols = step.cloud()
        if step.index == pcd_step:
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts.astype(np.float64)))
            pcd.colors = o3d.utility.Vector3dVector(cols.astype(np.float64))
            o3d.io.write_point_cloud(str(d / "capture.pcd"), pcd)
        else:
            shutil.copy(step.path / "cloud.ply", d / "capture.ply")
        for p in step.images.values():
            shutil.copy(p, d / p.name)
        if step.index != 2:  # one step without a logged action
            shutil.copy(step.path / "action.json", d / "action.json")
    if final:
        (dest / "final").mkdir()
        shutil.copy(trial / "final" / "cloud.ply", dest / "final" / "final_cloud.ply")
        for p in r.final_images().values():
            shutil.copy(p, dest / "final" / p.name)
    return dest


def test_import_round_trip(sim_trial, tmp_path, capsys):
    src = _export(sim_trial, tmp_path / "captures")
    out = tmp_path / "imported"
    assert main(["import", str(src), "--out", str(out), "--prompt", "line", "--seed", "0"]) == 0
    r, sim = TrialReader(out), TrialReader(sim_trial)
    assert r.status == "done" and r.source == "human" and r.prompt == "line" and r.shape == "line"
    assert "import" in r.meta["command"] and r.meta["config"]["src"] == str(src.resolve())
    assert r.meta["backends"]["world"] == "import" and r.meta["timings"]["perception"] > 0
    steps, originals = r.steps(), sim.steps()
    assert [s.index for s in steps] == [0, 1, 2, 3]
    for s, o, name in zip(steps, originals, NAMES):
        assert s.action["imported_from"] == name
        if o.index == 2:
            assert s.action["kind"] == "capture" and "cell" not in s.action
        else:
            assert s.action["kind"] == "place" and s.action["cell"] == o.action["cell"]
            assert s.action["recorded_step"] == o.index
        (p1, c1), (p0, c0) = s.cloud(), o.cloud()
        assert np.allclose(p1, p0, atol=1e-6) and np.abs(c1 - c0).max() <= 1 / 255 + 1e-6
        assert set(s.images) == set(o.images)
        from PIL import Image

        for key in o.images:  # images are copied pixel for pixel
            assert np.array_equal(np.asarray(Image.open(s.images[key])), np.asarray(Image.open(o.images[key])))
        cl, ocl = s.clusters(), o.clusters()
        assert cl["clusters"].shape == (10, 256, 3)
        # the same perception on the same capture (colours rounded to 8 bits by the .ply): same regions
        assert np.abs(cl["centroids"] - ocl["centroids"]).max() < 2e-3
        assert abs(len(cl["clay"]) - len(ocl["clay"])) <= 0.02 * len(ocl["clay"])
    assert steps[1].clusters()["from_previous"].shape == (10,)  # warm-started from the step before
    f1, f0 = r.final_cloud()[0], sim.final_cloud()[0]
    assert np.array_equal(f1, f0)
    assert set(r.final_images()) == {(c, px) for c in ("top", "iso") for px in (224, 512)}
    # importing again gives the same clusters (deterministic for the seed)
    again = tmp_path / "again"
    import_captures(ImportConfig(src=str(src), prompt="line"), again, progress=False)
    for a, b in zip(r.steps(), TrialReader(again).steps()):
        assert np.array_equal(a.clusters()["clusters"], b.clusters()["clusters"])


def test_without_final_the_last_step_is_final_and_resume(sim_trial, tmp_path):
    src = _export(sim_trial, tmp_path / "captures", final=False, pcd_step=None)
    out = tmp_path / "t"
    cfg = ImportConfig(src=str(src), prompt="a line", source="robot", seed=3)
    import_captures(cfg, out, progress=False)
    r = TrialReader(out)
    assert r.source == "robot" and r.seed == 3 and r.shape == "line"
    assert np.array_equal(r.final_cloud()[0], r.steps()[-1].cloud()[0])
    assert set(r.final_images()) == {("top", 224), ("iso", 224)}
    # cut short after two steps: the resumed import equals the whole one
    cut = tmp_path / "cut"
    shutil.copytree(out, cut)
    shutil.rmtree(cut / "final")
    for name in ("0002", "0003"):
        shutil.rmtree(cut / "steps" / name)
    import_captures(cfg, cut, resume=True, progress=False)
    assert TrialReader(cut).status == "done"
    for a, b in zip(TrialReader(out).steps(), TrialReader(cut).steps()):
        assert np.array_equal(a.clusters()["clusters"], b.clusters()["clusters"])
    assert np.array_equal(TrialReader(cut).final_cloud()[0], r.final_cloud()[0])


def test_bad_captures_exit_2(sim_trial, tmp_path, capsys):
    def err(argv):
        rc = main(argv)
        return rc, capsys.readouterr().err.strip().splitlines()[-1]

    rc, e = err(["import", str(tmp_path / "missing"), "--out", str(tmp_path / "o1"), "--prompt", "X"])
    assert rc == 2 and "missing" in e and not (tmp_path / "o1").exists()
    src = _export(sim_trial, tmp_path / "caps", final=False, pcd_step=None)
    rc, e = err(["import", str(src), "--out", str(tmp_path / "o2")])
    assert rc == 2 and "prompt" in e and not (tmp_path / "o2").exists()
    (src / "take12").mkdir()
    (src / "take12" / "notes.txt").write_text("forgot the cloud")
    rc, e = err(["import", str(src), "--out", str(tmp_path / "o3"), "--prompt", "X"])
    assert rc == 2 and "take12" in e and "no cloud" in e and not (tmp_path / "o3").exists()
    shutil.rmtree(src / "take12")
    (src / "take9" / "action.json").write_text("{not json")
    rc, e = err(["import", str(src), "--out", str(tmp_path / "o4"), "--prompt", "X"])
    assert rc == 2 and "take9" in e and "action.json" in e
    (src / "take9" / "action.json").unlink()
    rc, e = err(["import", str(src), "--out", str(sim_trial), "--prompt", "X"])
    assert rc == 2 and "already holds a trial" in e
    assert read_json(sim_trial / "trial.json")["source"] == "oracle"
