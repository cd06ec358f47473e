"""`sculpt trials`: the trial list, the executors, failures recorded, resume by skipping what is done.

The batches are tiny: oracle trials of 'line' (4 cells) at the ci preset without refinement, and a
pipeline trial made to fail at once (the 'replay' backend pointed at a missing cache folder).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from pipeline.cli.main import main
from pipeline.common.errors import InputError
from pipeline.common.io import read_json
from pipeline.runner import TrialConfig
from pipeline.runner.batch import (EXECUTORS, BatchConfig, TrialSpec, grid, parse_seeds, read_trial_file, run_batch,
                                   slug)
from pipeline.runner.trial import run_trial
from pipeline.trial import TrialReader


def test_slug_and_names():
    assert slug("X") == "x" and slug("  a Tall line!! ") == "a-tall-line" and slug("???") == "prompt"
    assert TrialSpec("a tall line", 3, "oracle").name == "a-tall-line-oracle-s3"


def test_seeds_and_grid():
    assert parse_seeds("0,1") == [0, 1] and parse_seeds("2-4,7") == [2, 3, 4, 7]
    for bad in ("a", "3-1", "1,,2"):
        with pytest.raises(InputError, match="seeds"):
            parse_seeds(bad)
    g = grid(["X", "line"], [0, 1], ["pipeline", "oracle"])
    assert len(g) == 8 and g[0] == TrialSpec("X", 0, "pipeline") and g[-1] == TrialSpec("line", 1, "oracle")


def test_trial_files(tmp_path):
    (tmp_path / "t.csv").write_text("prompt,seed,source\nX,1,oracle\nline,,\n")
    assert read_trial_file(tmp_path / "t.csv") == [TrialSpec("X", 1, "oracle"), TrialSpec("line", 0, "pipeline")]
    (tmp_path / "t.json").write_text(json.dumps({"trials": [{"prompt": "T", "seed": 2}]}))
    assert read_trial_file(tmp_path / "t.json") == [TrialSpec("T", 2, "pipeline")]
    (tmp_path / "bad.csv").write_text("prompt,seed,source\nX,0,oracle\nX,zero,oracle\n")
    with pytest.raises(InputError, match=r"bad.csv: row 3: field 'seed'.*'zero'"):
        read_trial_file(tmp_path / "bad.csv")
    (tmp_path / "src.json").write_text(json.dumps([{"prompt": "X", "source": "robot"}]))
    with pytest.raises(InputError, match=r"trial 0: field 'source'.*'robot'"):
        read_trial_file(tmp_path / "src.json")
    (tmp_path / "nohead.csv").write_text("X,0\n")
    with pytest.raises(InputError, match="'prompt' column"):
        read_trial_file(tmp_path / "nohead.csv")


def test_batch_validation():
    assert EXECUTORS.names() == ["inline", "local", "ray"]
    with pytest.raises(InputError, match="Available: inline, local, ray"):
        BatchConfig(trials=[TrialSpec("X")], executor="slurm", trial=TrialConfig(max_refine_steps=0)).validate()
    with pytest.raises(InputError, match="same trial folder"):
        BatchConfig(trials=[TrialSpec("X"), TrialSpec("x")], trial=TrialConfig(max_refine_steps=0)).validate()
    with pytest.raises(InputError, match="action-model"):
        BatchConfig(trials=[TrialSpec("X")]).validate()  # pipeline refinement without a checkpoint
    assert BatchConfig(trials=[TrialSpec("X", 0, "oracle")]).validate()  # the oracle needs none


def test_bad_batch_input_exits_2_before_running(tmp_path, capsys):
    rc = main(["trials", "--prompt", "X", "--sources", "oracle,robot", "--out", str(tmp_path / "b")])
    assert rc == 2 and "robot" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    rc = main(["trials", "--prompt", "X", "--preset", "huge", "--sources", "oracle", "--out", str(tmp_path / "b")])
    assert rc == 2 and "huge" in capsys.readouterr().err and not (tmp_path / "b").exists()
    rc = main(["trials", "--file", str(tmp_path / "none.csv"), "--out", str(tmp_path / "b")])
    assert rc == 2 and "none.csv" in capsys.readouterr().err


class Killed(BaseException):
    """Stands for SIGKILL (not an Exception, so nothing is recorded)."""


def _rows(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as f:
        return {r["trial"]: r for r in csv.DictReader(f)}


def test_batch_records_failures_skips_done_and_resumes_unfinished(tmp_path):
    out = tmp_path / "batch"
    # a trial killed once its second placement (step 1) was written, already in the batch folder
    def kill(i, info):
        if i == 1:
            raise Killed()

    with pytest.raises(Killed):
        run_trial(TrialConfig(prompt="line", seed=1, source="oracle", max_refine_steps=0), out / "line-oracle-s1",
                  on_step=kill)
    (tmp_path / "trials.csv").write_text("prompt,seed,source\nline,1,oracle\nline,0,pipeline\n")
    argv = ["trials", "--file", str(tmp_path / "trials.csv"), "--out", str(out), "--max-refine-steps", "0",
            "--workers", "2", "--llm", "replay", "--llm-option", f"cache_dir={tmp_path / 'no-such-cache'}",
            "--no-progress"]
    assert main(argv) == 1  # one trial failed
    rows = _rows(out)
    assert list(rows) == ["line-oracle-s1", "line-pipeline-s0"]
    assert rows["line-oracle-s1"]["status"] == "done"
    bad = rows["line-pipeline-s0"]
    assert bad["status"] == "failed" and "cache_dir" in bad["reason"] and "no-such-cache" in bad["reason"]
    assert TrialReader(out / "line-pipeline-s0").meta["reason"] == bad["reason"]
    r = TrialReader(out / "line-oracle-s1")
    assert r.status == "done" and [s.index for s in r.steps()] == [0, 1, 2, 3] and r.has_final()
    resumed = TrialReader(out / "line-oracle-s1").events()
    assert [e["kind"] for e in resumed].count("trial_resumed") == 1
    assert [e["completed_steps"] for e in resumed if e["kind"] == "trial_resumed"] == [2]
    batch = read_json(out / "trials.json")
    assert batch["config"]["trial"]["max_refine_steps"] == 0 and batch["config"]["workers"] == 2
    assert [t["seed"] for t in batch["config"]["trials"]] == [1, 0]
    assert read_json(out / "line-oracle-s1" / "trial.json")["config"]["source"] == "oracle"

    # again: the done trials are skipped untouched, the failed one is tried again
    done_before = (out / "line-oracle-s1" / "trial.json").read_text()
    assert main(argv) == 1
    rows = _rows(out)
    assert rows["line-oracle-s1"]["reason"] == "skipped: already done" and rows["line-oracle-s1"]["seconds"] == "0.0"
    assert (out / "line-oracle-s1" / "trial.json").read_text() == done_before
    assert rows["line-pipeline-s0"]["status"] == "failed"
    # a done trial of another config is neither skipped as done nor rewritten
    assert main(argv[:-1] + ["--candidates", "3", "--no-progress"]) == 1
    row = _rows(out)["line-oracle-s1"]
    assert row["status"] == "failed" and "different config (fields oracle_candidates)" in row["reason"]
    assert (out / "line-oracle-s1" / "trial.json").read_text() == done_before


@pytest.mark.slow
def test_two_oracle_trials_on_local_processes_and_on_ray(tmp_path):
    pytest.importorskip("ray", reason="the 'ray' extra is not installed")
    cfg = BatchConfig(trials=grid(["line"], [0, 1], ["oracle"]), executor="ray", workers=2, trial=TrialConfig(max_refine_steps=0))
    rows = run_batch(cfg, tmp_path / "ray", progress=False)
    assert [(r["trial"], r["status"]) for r in rows] == [("line-oracle-s0", "done"), ("line-oracle-s1", "done")]
    local = run_batch(BatchConfig(trials=grid(["line"], [1], ["oracle"]), trial=TrialConfig(max_refine_steps=0)), tmp_path / "local",
                      progress=False)
    assert local[0]["status"] == "done"
    a = TrialReader(tmp_path / "ray" / "line-oracle-s1").final_cloud()[0]
    b = TrialReader(tmp_path / "local" / "line-oracle-s1").final_cloud()[0]
    assert (a == b).all()  # the executor does not change a trial


def test_batch_workers_trial_count_is_checked():
    from pipeline.runner.batch import BatchConfig, grid

    with pytest.raises(InputError, match="trials_per_worker"):
        BatchConfig(trials=grid(["X"], [0], ["oracle"]), trials_per_worker=0).validate()
    cfg = BatchConfig(trials=grid(["X"], [0], ["oracle"]), trial=TrialConfig(world={"placement_error": 0.001}))
    assert cfg.trial_config(cfg.trials[0]).world == {"placement_error": 0.001}


def test_worker_chunks_keep_every_worker_busy_and_every_job_once():
    from pipeline.common.executors import worker_chunks

    jobs = list(range(10))
    for workers, per in [(1, 4), (2, 4), (2, 1), (3, 100), (16, 4)]:
        chunks = worker_chunks(jobs, workers, per)
        assert sorted(j for c in chunks for j in c) == jobs
        assert max(len(c) for c in chunks) <= per
        assert len(chunks) >= min(workers, len(jobs))
    assert worker_chunks(list(range(4)), 2, 4) == [[0, 2], [1, 3]]
    assert worker_chunks([], 2, 4) == []


def _hold_lock(root: str, ready, release) -> None:  # in a child process: hold the trial's lock until told
    from pipeline.trial.lock import trial_lock

    with trial_lock(root):
        ready.set()
        release.wait(30)


def test_a_second_writer_of_a_trial_fails_at_once_and_touches_nothing(tmp_path, capsys):
    import multiprocessing

    from pipeline.runner.batch import run_job
    from pipeline.trial.lock import TrialBusy

    root = tmp_path / "t"
    ctx = multiprocessing.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold_lock, args=(str(root), ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        cfg = TrialConfig(prompt="line", preset="ci", source="oracle", max_refine_steps=0)
        with pytest.raises(TrialBusy, match=f"pid {holder.pid}"):
            run_trial(cfg, root)
        res = run_job({"name": "t", "config": cfg.__dict__ | {}, "out": str(root)})
        assert res["status"] == "busy" and str(holder.pid) in res["reason"]
        assert sorted(p.name for p in root.iterdir()) == [".lock"]  # nothing written beside the lock
        assert main(["run", "--prompt", "line", "--preset", "ci", "--out", str(root), "--max-refine-steps", "0"]) == 2
        assert f"pid {holder.pid}" in capsys.readouterr().err  # one line, exit 2
        assert sorted(p.name for p in root.iterdir()) == [".lock"]
    finally:
        release.set()
        holder.join(30)
    meta = run_trial(TrialConfig(prompt="line", preset="ci", source="oracle", max_refine_steps=0), root)
    assert meta["status"] == "done"  # the lock went with its process


def _orphan(pid_file: str, out: str) -> None:  # a batch process whose worker outlives it
    import multiprocessing
    import os

    from pipeline.common.executors import exit_with_parent

    def worker(parent_pid, out):
        import time
        exit_with_parent(parent_pid, poll_s=0.05)
        for i in range(600):
            Path(out).write_text(str(i))
            time.sleep(0.05)

    ctx = multiprocessing.get_context("fork")
    p = ctx.Process(target=worker, args=(os.getpid(), out))
    p.start()
    Path(pid_file).write_text(str(p.pid))
    os._exit(0)  # the batch process dies (as under kill -9): its worker must not go on


def test_a_worker_exits_when_its_batch_process_is_killed(tmp_path):
    import multiprocessing
    import os
    import time

    ctx = multiprocessing.get_context("spawn")
    out, pid_file = tmp_path / "beat", tmp_path / "worker.pid"
    parent = ctx.Process(target=_orphan, args=(str(pid_file), str(out)))
    parent.start()
    parent.join(60)
    worker_pid = int(pid_file.read_text())
    deadline = time.time() + 10
    while time.time() < deadline:
        try:
            os.kill(worker_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(worker_pid, 9)
        pytest.fail("the worker went on after its batch process died")
