"""File formats and the trial directory writer/reader."""

import json

import numpy as np
import pytest

from pipeline.common.errors import InputError
from pipeline.common.io import append_jsonl, read_jsonl, read_ply, write_ply
from pipeline.trial import TrialReader, TrialWriter


def test_ply_roundtrip_with_colors(tmp_path, rng):
    pts = rng.normal(size=(100, 3)).astype(np.float32)
    col = rng.uniform(size=(100, 3)).astype(np.float32)
    write_ply(tmp_path / "c.ply", pts, col)
    p2, c2 = read_ply(tmp_path / "c.ply")
    np.testing.assert_array_equal(p2, pts)
    np.testing.assert_allclose(c2, col, atol=1 / 255)


def test_ply_ascii_is_read(tmp_path):
    text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 2 3\n"
    (tmp_path / "a.ply").write_text(text)
    p, c = read_ply(tmp_path / "a.ply")
    assert p.shape == (2, 3) and c is None and p[1, 2] == 3


def test_ply_bad_file_names_it(tmp_path):
    (tmp_path / "bad.ply").write_text("hello")
    with pytest.raises(InputError, match="bad.ply"):
        read_ply(tmp_path / "bad.ply")


def test_jsonl_torn_last_line_is_skipped(tmp_path):
    p = tmp_path / "e.jsonl"
    append_jsonl(p, {"a": 1})
    with open(p, "a") as f:
        f.write('{"a": 2')  # a kill mid-line
    assert read_jsonl(p) == [{"a": 1}]


def test_trial_writer_layout_and_resume(tmp_path, rng):
    root = tmp_path / "trial"
    w = TrialWriter.create(root, prompt="X", seed=3, config={"preset": "ci"})
    w.write_plan({"prompt": "X", "cells": [[2, 2, 0]], "iterations": [], "prior": None})
    img = np.zeros((8, 8, 3), np.uint8)
    w.write_step(0, action={"kind": "place", "cell": [2, 2, 0]}, cloud=rng.normal(size=(10, 3)),
                 clusters={"clusters": np.zeros((10, 256, 3), np.float32)}, images={("iso", 224): img})
    # a step cut short by a kill: folder without its completion mark
    (root / "steps" / "0001").mkdir()
    with pytest.raises(InputError, match="already holds a trial"):
        TrialWriter.create(root, prompt="X", seed=3, config={})
    w2 = TrialWriter.resume(root)
    assert w2.completed_steps() == [0]
    assert not (root / "steps" / "0001").exists()
    with pytest.raises(InputError, match="never rewritten"):
        w2.write_step(0, action={}, cloud=np.zeros((1, 3)))
    w2.write_final(cloud=np.zeros((5, 3)), images={("iso", 512): img})
    w2.set_status("done", timings={"total": 1.0})
    r = TrialReader(root)
    assert r.status == "done" and r.prompt == "X" and r.seed == 3
    steps = r.steps()
    assert [s.index for s in steps] == [0] and ("iso", 224) in steps[0].images
    assert steps[0].clusters()["clusters"].shape == (10, 256, 3)
    assert ("iso", 512) in r.final_images()
    kinds = [e["kind"] for e in r.events()]
    assert kinds[0] == "trial_started" and "trial_resumed" in kinds and kinds[-1] == "status"
    assert json.loads((root / "trial.json").read_text())["config"] == {"preset": "ci"}


def test_reader_rejects_non_trial(tmp_path):
    with pytest.raises(InputError, match="not a trial directory"):
        TrialReader(tmp_path)
