"""Many trials at once (`sculpt trials`): prompts x seeds x sources, in this process, on local
processes or on Ray.

Each trial goes to ``<out>/<slug(prompt)>-<source>-s<seed>/`` and runs through ``run_trial`` (in a
worker process, except on the 'inline' executor). A trial that fails is recorded (status and reason)
and the others go on; running the same batch again skips the trials already done and resumes the
unfinished ones. The batch writes ``<out>/trials.json`` (its full config) before anything runs and
``<out>/summary.csv`` at the end.

The trials run on an executor of ``pipeline.common.executors`` (its registry, ``EXECUTORS``): 'inline'
(this process, one trial after another), 'local' (``workers`` processes, ``trials_per_worker`` trials
per fresh process) or 'ray' (one Ray task per trial, a local Ray unless ``address`` names a cluster).
A trial whose worker died is recorded failed ('worker died: ...', 'ray task failed: ...') unless its
folder says it was done.
"""

from __future__ import annotations

import csv
import re
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Iterable

from pipeline.common.errors import InputError
from pipeline.common.executors import EXECUTORS, TaskFailed
from pipeline.common.io import read_json, write_json
from pipeline.trial import layout
from pipeline.trial.lock import TrialBusy

from .config import TrialConfig

SUMMARY_COLUMNS = ("trial", "prompt", "source", "seed", "status", "reason", "seconds")


def slug(prompt: str) -> str:
    """A folder-safe name of a prompt: 'a tall Line!' -> 'a-tall-line', 'X' -> 'x'."""
    s = re.sub(r"[^a-z0-9]+", "-", prompt.strip().lower()).strip("-")
    return s[:60].strip("-") or "prompt"


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a batch: what differs between the trials of a batch."""

    prompt: str
    seed: int = 0
    source: str = "pipeline"  # 'pipeline' or 'oracle'

    @property
    def name(self) -> str:
        """The trial's folder name inside the batch: '<slug(prompt)>-<source>-s<seed>'."""
        return f"{slug(self.prompt)}-{self.source}-s{self.seed}"


@dataclass
class BatchConfig:
    """A batch of trials and what they share (written to <out>/trials.json).

    ``trial`` is the template every trial's TrialConfig is made from (its prompt, seed and source come
    from each TrialSpec); the other fields say how the batch runs."""

    trials: list = field(default_factory=list)  # TrialSpec (or dicts with prompt, seed, source)
    trial: TrialConfig = field(default_factory=TrialConfig)  # what every trial shares
    executor: str = "local"  # pipeline.common.executors: inline (this process), local (process pool) or ray
    workers: int = 1  # local: processes at once; ray: 0 means as many as Ray has CPUs
    # trials a worker process runs before it is replaced: later trials reuse its imports and its Taichi
    # runtime and kernels (seconds per trial); the bound caps what a process accumulates over trials
    trials_per_worker: int = 4
    address: str | None = None  # ray: the cluster's address; None starts a local Ray

    def __post_init__(self):
        self.trials = [t if isinstance(t, TrialSpec) else TrialSpec(**t) for t in self.trials]
        if isinstance(self.trial, dict):
            from pipeline.common.config import from_dict

            self.trial = from_dict(TrialConfig, self.trial, source="batch trial template")

    def trial_config(self, spec: TrialSpec) -> TrialConfig:
        """The TrialConfig of one trial of the batch: the template with the spec's prompt, seed and
        source, and the fields other sculptors own at their defaults (sculptors.SculptorTraits), so a
        trial's config is the same whatever the other sources of its batch were given."""
        from .sculptors import SCULPTORS, unused_fields

        default = TrialConfig()
        own = {"world": dict(self.trial.world), "llm_options": dict(self.trial.llm_options)}  # not shared
        if spec.source in SCULPTORS:  # an unknown source is refused by validate()
            own.update({name: getattr(default, name) for name in unused_fields(spec.source)})
        return replace(self.trial, prompt=spec.prompt, seed=int(spec.seed), source=spec.source, **own)

    def validate(self) -> "BatchConfig":
        """Check every trial's config and the executor before anything runs."""
        EXECUTORS.get(self.executor)
        if not self.trials:
            raise InputError("the batch has no trials (give --prompt or --file)", field="trials")
        if int(self.workers) < 0 or (self.executor == "local" and int(self.workers) < 1):
            raise InputError("workers must be 1 or more", field="workers", value=self.workers)
        if int(self.trials_per_worker) < 1:
            raise InputError("trials_per_worker must be 1 or more", field="trials_per_worker",
                             value=self.trials_per_worker)
        names: dict[str, TrialSpec] = {}
        for spec in self.trials:
            self.trial_config(spec).validate()  # an unknown source: InputError naming the sculptors
            other = names.setdefault(spec.name, spec)
            if other != spec:
                raise InputError(f"prompts {other.prompt!r} and {spec.prompt!r} give the same trial folder "
                                 f"{spec.name!r}; reword one", field="prompt", value=spec.prompt)
        return self

    def to_dict(self) -> dict:
        return asdict(self)


# --- the trial list ------------------------------------------------------------------------------
def parse_seeds(text: str) -> list[int]:
    """'0,1,5' -> [0, 1, 5]; '0-3' -> [0, 1, 2, 3]; mixed forms allowed."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)", part)
        try:
            if m:
                lo, hi = int(m[1]), int(m[2])
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise InputError("seeds are integers separated by commas, or ranges like 0-3", field="seeds",
                             value=text) from None
    return out


def grid(prompts: Iterable[str], seeds: Iterable[int], sources: Iterable[str]) -> list[TrialSpec]:
    """Every prompt x seed x source, in that order (prompt outermost)."""
    return [TrialSpec(p, int(s), src) for p in prompts for src in sources for s in seeds]


def _spec_from_row(row: dict, where: str) -> TrialSpec:
    prompt = row.get("prompt")
    if not isinstance(prompt, str) or not prompt.strip():
        raise InputError("needs a non-empty 'prompt'", file=where, field="prompt", value=prompt)
    seed = row.get("seed", 0)
    try:
        seed = int(seed) if seed not in (None, "") else 0
    except (TypeError, ValueError):
        raise InputError("seed must be an integer", file=where, field="seed", value=seed) from None
    source = row.get("source") or "pipeline"
    source = source.strip() if isinstance(source, str) else source
    from .sculptors import SCULPTORS

    if source not in SCULPTORS:
        raise InputError(f"source must be one of {', '.join(SCULPTORS.names())}", file=where, field="source",
                         value=source)
    return TrialSpec(prompt.strip(), seed, source)


def read_trial_file(path: str | Path) -> list[TrialSpec]:
    """Trials from a .json (a list of {prompt, seed, source}, or {"trials": [...]}) or .csv (columns
    prompt, seed, source; seed and source optional, default 0 and pipeline)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("trial file not found", file=str(path))
    if path.suffix.lower() == ".json":
        data = read_json(path)  # InputError naming the file when not JSON
        rows = data.get("trials") if isinstance(data, dict) else data
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise InputError("must hold a list of {prompt, seed, source} objects (or {'trials': [...]})",
                             file=str(path))
        return [_spec_from_row(r, f"{path}: trial {n}") for n, r in enumerate(rows)]
    if path.suffix.lower() == ".csv":
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            if not reader.fieldnames or "prompt" not in reader.fieldnames:
                raise InputError("needs a header row with a 'prompt' column (and optional seed, source)",
                                 file=str(path))
            return [_spec_from_row(r, f"{path}: row {n + 2}") for n, r in enumerate(reader)]
    raise InputError(f"unsupported trial file type '{path.suffix}' (use .json or .csv)", file=str(path))


# --- one trial, in a worker process --------------------------------------------------------------
def trial_state(out: Path) -> str:
    """'new' (no trial.json), or the trial's status: 'done', 'running' (cut short), 'failed'."""
    p = Path(out) / layout.TRIAL_JSON
    if not p.exists():
        return "new"
    try:
        return read_json(p).get("status", "running")
    except ValueError:
        return "running"


def _config_diff(trial: Path, cfg: TrialConfig) -> list[str]:
    """Fields in which the trial's stored config differs from ``cfg``."""
    return cfg.differences(read_json(Path(trial) / layout.TRIAL_JSON).get("config", {}))


def run_job(job: dict) -> dict:
    """Run (or resume) one trial; never raises. job: {name, config (TrialConfig dict), out}.

    Returns {name, status, reason, seconds}: seconds is the wall time of this run.
    """
    from pipeline.common.config import from_dict

    from .trial import run_trial

    t0 = time.perf_counter()
    out = Path(job["out"])
    try:
        cfg = from_dict(TrialConfig, job["config"], source=job["name"])
        meta = run_trial(cfg, out, resume=trial_state(out) != "new")
        status, reason = meta.get("status"), meta.get("reason")
    except TrialBusy as e:  # another process writes this trial: leave its files alone
        status, reason = "busy", str(e)
    except BaseException as e:  # noqa: BLE001 - a broken trial is recorded, the batch goes on
        status, reason = "failed", f"{type(e).__name__}: {e}"
        if (out / layout.TRIAL_JSON).exists():
            try:
                from pipeline.trial import TrialWriter

                w = TrialWriter(out)
                if w.meta().get("status") == "running":
                    w.event("error", reason=reason)
                    w.set_status("failed", reason=reason)
            except Exception:
                pass
        if isinstance(e, KeyboardInterrupt):
            raise
    return {"name": job["name"], "status": status, "reason": reason, "seconds": time.perf_counter() - t0}


def lost_trial(job: dict, failed: TaskFailed) -> dict:
    """run_job's result for a trial whose worker died: done if its folder says so (it finished before
    the worker went), else failed with the executor's reason."""
    if trial_state(Path(job["out"])) == "done":
        return {"name": job["name"], "status": "done", "reason": None, "seconds": None}
    return {"name": job["name"], "status": "failed", "reason": failed.reason, "seconds": None}


# --- the batch -----------------------------------------------------------------------------------
def _summary_row(spec: TrialSpec, result: dict) -> dict:
    sec = result.get("seconds")
    return {"trial": spec.name, "prompt": spec.prompt, "source": spec.source, "seed": spec.seed,
            "status": result.get("status"), "reason": result.get("reason") or "",
            "seconds": "" if sec is None else round(float(sec), 2)}


def write_summary(out: Path, rows: list[dict]) -> Path:
    """<out>/summary.csv with SUMMARY_COLUMNS, one row per trial in batch order."""
    path = Path(out) / "summary.csv"
    tmp = path.with_name(".summary.csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)
    return path


def run_batch(cfg: BatchConfig, out: str | Path, *, progress: bool = True,
              command: list[str] | None = None) -> list[dict]:
    """Run every trial of ``cfg`` into ``out``; returns the summary rows (SUMMARY_COLUMNS) in batch order.

    Trials already done are skipped (their row says status done, reason 'skipped: already done'; a done
    trial of a different config is reported failed, untouched), unfinished or failed ones are resumed,
    new ones started. A failed trial does not stop the others.
    """
    import sys

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cfg.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "trials.json", {"config": cfg.to_dict(), "command": command if command is not None else sys.argv,
                                     "trials": [s.name for s in cfg.trials]})
    specs = {s.name: s for s in cfg.trials}
    results: dict[str, dict] = {}
    jobs = []
    for spec in cfg.trials:
        if spec.name in results or any(j["name"] == spec.name for j in jobs):
            continue  # the same trial listed twice runs once
        if trial_state(out / spec.name) == "done":
            diff = _config_diff(out / spec.name, cfg.trial_config(spec))
            if diff:  # a finished trial of another config: never rewritten, never passed off as this one
                results[spec.name] = {"name": spec.name, "status": "failed", "seconds": 0.0,
                                      "reason": f"{out / spec.name / layout.TRIAL_JSON}: holds a done trial with a "
                                                f"different config (fields {', '.join(diff)}); use another --out"}
            else:
                results[spec.name] = {"name": spec.name, "status": "done", "reason": "skipped: already done",
                                      "seconds": 0.0}
            continue
        jobs.append({"name": spec.name, "out": str(out / spec.name), "config": asdict(cfg.trial_config(spec))})
    console = Console(stderr=True)
    with Progress(TextColumn("trials"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.fields[last]}"), console=console, disable=not progress) as bar:
        task = bar.add_task("trials", total=len(specs), completed=len(results), last="")
        if jobs:
            run = EXECUTORS.get(cfg.executor)
            for job, res in run(run_job, jobs, workers=int(cfg.workers), per_worker=int(cfg.trials_per_worker),
                                address=cfg.address):
                res = lost_trial(job, res) if isinstance(res, TaskFailed) else res
                results[res["name"]] = res
                bar.update(task, advance=1, last=f"{res['name']}: {res['status']}")
    rows = [_summary_row(specs[name], results[name]) for name in specs]
    write_summary(out, rows)
    return rows


def print_summary(rows: list[dict], console=None) -> None:
    """The summary as a rich table (on stderr by default)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console(stderr=True)
    table = Table(title=f"{len(rows)} trials: {sum(r['status'] == 'done' for r in rows)} done, "
                        f"{sum(r['status'] != 'done' for r in rows)} not")
    for col in SUMMARY_COLUMNS:
        table.add_column(col, overflow="fold", max_width=60 if col == "reason" else None)
    for r in rows:
        table.add_row(*(str(r[c]) for c in SUMMARY_COLUMNS))
    console.print(table)
