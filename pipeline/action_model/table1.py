"""The paper's Table 1: every representation (Cluster, Full, Flow) x model (VINN, NN-greedy, DM frozen,
DM unfrozen, DM end-to-end), plus Random; validation and test MSE on normalised actions (mean and std
over training seeds) and the synthetic-goal experiment (CD, EMD, HD in metres, mean and std over runs,
and the fraction of runs that moved the selected cluster toward its sub-goal).

Work (checkpoints, per-run results) goes under ``work``; it resumes: trained runs and recorded results
are reused. The report goes to ``out``: table1.md, table1.csv, config.json, and the raw results.
"""

from __future__ import annotations

import csv
import math
import shlex
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pipeline.common.config import changed_fields, dotted_get, json_form, to_dict, with_defaults
from pipeline.common.errors import InputError
from pipeline.common.io import append_jsonl, read_json, read_jsonl, write_json
from pipeline.world.base import ACTION_KEYS

from .evaluate import GoalConfig, mse, mse_per_dim
from .grasp_data import PRESS_DIMS, PRIMITIVES, SPLITS
from .representation import REPRESENTATIONS, check_representation, frame_anchors, from_frame
from .train import MODES, ActionConfig, PretrainConfig

POLICY_KEYS = ("vinn", "nn_greedy", *MODES)  # the rows trained per representation (Random is apart)
# The press model of each row (Table1Config.primitives holding 'press'): trained on the press tuples,
# keyed 'press_' + the grasp row's key; in the goal experiment a 'flatten' sub-goal is acted on by it.
PRESS_PREFIX = "press_"

MODEL_LABELS = {"vinn": "VINN", "nn_greedy": "NN-greedy", "frozen": "DM frozen", "unfrozen": "DM unfrozen",
                "end_to_end": "DM end-to-end", "random": "Random"}
MODEL_LABELS.update({PRESS_PREFIX + k: f"{v} (press)" for k, v in list(MODEL_LABELS.items())})
# A reference row beside Random, in the synthetic-goal experiment on modification sub-goals only: the
# pipeline's geometric rules (grasp rule, press rule) given the modification itself, which no learned row
# sees; it has no MSE (a recorded tuple has no modification to give it).
RULE_KEY = "rule"
MODEL_LABELS[RULE_KEY] = "Rules (given the modification)"
REP_LABELS = {"flow": "Flow", "cluster": "Cluster", "full": "Full", "context": "Context", "-": "-"}
COLUMNS = ["representation", "model", "val_mse", "val_mse_std", "test_mse", "test_mse_std", "cd", "cd_std",
           "emd", "emd_std", "hd", "hd_std", "moved_toward_goal"]


@dataclass
class Table1Config:
    """The full Table 1 run (nested configs take dotted --set overrides, e.g. pretrain.epochs=5)."""

    data: str = ""  # grasp dataset folder (sculpt train collect)
    out: str = "reports/table1"  # report folder
    work: str = "runs/table1"  # checkpoints and per-run results
    model: str = "dm-small"  # architecture of every DM (configs/NAME.json)
    representations: tuple[str, ...] = REPRESENTATIONS
    seeds: tuple[int, ...] = (0, 1, 2)  # training seeds (mean +- std over these)
    knn_k: int = 5  # VINN's neighbours
    goal_experiment: bool = True  # run the synthetic-goal experiment in the clay world
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    actions: ActionConfig = field(default_factory=ActionConfig)
    goals: GoalConfig = field(default_factory=GoalConfig)
    # primitives with their own models: ('grasp',) as the paper; ('grasp', 'press') adds a press model per
    # row, trained on the dataset's press tuples (sculpt train collect --set press_share=...)
    primitives: tuple[str, ...] = ("grasp",)

    def keys(self, rep: str) -> tuple[str, ...]:
        """The row keys recorded for representation ``rep`` ('-': Random)."""
        base = ("random",) if rep == "-" else POLICY_KEYS
        keys = base + tuple(PRESS_PREFIX + k for k in base) if "press" in self.primitives else base
        if rep == "-" and self.goal_experiment and self.goals.subgoal == "modification":
            keys += (RULE_KEY,)
        return keys


def debug_table1(cfg: Table1Config) -> Table1Config:
    """Seconds-to-minutes version: tiny model, one seed, few steps, 2 goal runs at the ci preset."""
    from .train import debug_config

    return replace(cfg, model="dm-tiny", seeds=(0,), pretrain=debug_config(cfg.pretrain),
                   actions=debug_config(cfg.actions), goals=replace(cfg.goals, preset="ci", runs=2))


class _Results:
    """results.jsonl / goal_runs.jsonl (goal_runs-grasp.jsonl for grasp sub-goals) under work, keyed so a
    rerun skips what is recorded."""

    def __init__(self, work: Path, subgoal: str = "modification"):
        # each kind of synthetic sub-goal has its own runs; the paper's (modification) keeps the plain name
        goal_file = "goal_runs.jsonl" if subgoal == "modification" else f"goal_runs-{subgoal}.jsonl"
        self.mse_path, self.goal_path = work / "results.jsonl", work / goal_file
        self.mse = {(r["seed"], r["representation"], r["model"]): r for r in read_jsonl(self.mse_path)}
        self.goal = {(r["seed"], r["representation"], r["model"], r["run"]): r for r in read_jsonl(self.goal_path)}

    def add_mse(self, row: dict) -> None:
        self.mse[(row["seed"], row["representation"], row["model"])] = row
        append_jsonl(self.mse_path, row)

    def complete(self, seed: int, rep: str, goal_runs: int, keys: tuple[str, ...] = POLICY_KEYS) -> bool:
        """Whether every row of (seed, rep) is recorded: MSE and, when asked for, each goal run."""
        # a press model's goal runs are its grasp row's (it acts on that row's flatten sub-goals)
        return all((seed, rep, k) in self.mse and (k.startswith(PRESS_PREFIX) or all(
            (seed, rep, k, i) in self.goal for i in range(goal_runs))) for k in keys)

    def add_goal(self, row: dict) -> None:
        self.goal[(row["seed"], row["representation"], row["model"], row["run"])] = row
        append_jsonl(self.goal_path, row)


def _policies_for(cfg: Table1Config, ds, rep: str, seed: int, work: Path, progress: bool, log) -> dict:
    """Train (or reuse) the pre-training and the three DMs for one representation and seed, for each
    of ``cfg.primitives``; returns {model key: (policy, n_points)} for VINN, NN-greedy and the DMs,
    fitted on the train split of that primitive's tuples (press keys prefixed PRESS_PREFIX)."""
    from .baselines import BASELINES
    from .checkpoint import load_checkpoint
    from .policy import DirectPolicy
    from .pretrain_data import PretrainSet
    from .train import build_pretrain_set, dataset_inputs, dataset_targets, pretrain, train_actions

    base = work / f"seed{seed}"
    set_path = base / "pretrain_set.npz"
    pcfg = replace(cfg.pretrain, data=cfg.data, representation=rep, model=cfg.model, seed=seed)
    if set_path.exists():
        pairs = PretrainSet.load(set_path)
    else:
        log(f"seed {seed}: building {pcfg.n_pairs} synthetic pairs")
        pairs = build_pretrain_set(pcfg)
        pairs.save(set_path)
    log(f"seed {seed} {rep}: pre-training")
    pre = pretrain(pcfg, base / rep / "pretrain", resume=True, progress=progress, pairs=pairs)
    model, _ = load_checkpoint(pre)
    cache = work / "cache"
    out = {}
    for primitive in cfg.primitives:
        prefix = PRESS_PREFIX if primitive == "press" else ""
        for mode in MODES:
            log(f"seed {seed} {rep}: DM {mode}" + (" (press)" if prefix else ""))
            acfg = replace(cfg.actions, data=cfg.data, representation=rep, model=cfg.model, mode=mode, seed=seed,
                           pretrained=str(pre) if mode != "end_to_end" else "", primitive=primitive)
            ck = train_actions(acfg, base / rep / (prefix.replace("_", "-") + mode), resume=True, progress=progress,
                               data=ds)
            pol = DirectPolicy.from_checkpoint(ck)
            out[prefix + mode] = (pol, pol.model.cfg.n_points)
        tr = ds.of_primitive(primitive).part("train")
        s, g = dataset_inputs(tr, rep, model.cfg.n_points, cache)
        for name in ("vinn", "nn_greedy"):
            out[prefix + name] = (BASELINES.create(name, model=model, k=cfg.knn_k, seed=seed)
                                  .fit(s, g, dataset_targets(tr, rep)), model.cfg.n_points)
    return out


def _one_seed(cfg: Table1Config, debug: bool, seed: int) -> int:
    """One executor task of ``run_table1``: every row of ``seed`` into the shared work folder (its own
    report in work/report-seedN)."""
    run_table1(replace(cfg, seeds=(seed,), out=str(Path(cfg.work) / f"report-seed{seed}")), debug=debug,
               progress=False)
    return seed


def run_table1(cfg: Table1Config, *, debug: bool = False, progress: bool = True, command: list[str] | None = None,
               world_factory=None, executor: str = "inline", workers: int = 2) -> Path:
    """Train, evaluate and write the report; returns the report folder.

    executor (pipeline.common.executors): 'inline' trains the seeds one after another in this process;
    'local' or 'ray' trains each seed as its own task (``workers`` at once) into the shared work folder,
    then this process writes the report from what they recorded. Either way it resumes from the work
    folder."""
    import torch

    from .baselines import BASELINES
    from .grasp_data import load_dataset
    from .train import dataset_inputs

    if debug:
        cfg = debug_table1(cfg)
    for r in cfg.representations:
        check_representation(r)
    if not cfg.seeds:
        raise InputError("at least one seed is needed", field="seeds")
    ds = load_dataset(cfg.data)
    for name in ("train", "val", "test"):
        if not len(ds.part(name)):
            raise InputError(f"the dataset's {name} split is empty; collect more episodes", file=cfg.data)
    work, out = Path(cfg.work), Path(cfg.out)
    work.mkdir(parents=True, exist_ok=True)
    command = command or sys.argv
    fingerprint = dataset_fingerprint(ds)
    _check_same_data(work, ds, fingerprint)
    _check_same_training(work, cfg)
    write_json(work / "config.json", {"config": to_dict(cfg), "command": command, "debug": debug})
    log = (lambda m: print(f"[table1] {m}", file=sys.stderr, flush=True)) if progress else (lambda m: None)
    t0 = time.perf_counter()
    if executor != "inline" and len(cfg.seeds) > 1:
        import functools

        from pipeline.common.executors import EXECUTORS, TaskFailed

        run = EXECUTORS.get(executor)
        log(f"training seeds {list(cfg.seeds)} as {executor} tasks, {workers} at once")
        for seed, got in run(functools.partial(_one_seed, cfg, debug), list(cfg.seeds), workers=workers,
                             per_worker=1):
            if isinstance(got, TaskFailed):  # what it recorded stands: the same command resumes
                raise RuntimeError(f"seed {seed} was not trained ({got.reason}); run the same command again "
                                   "to resume")
            log(f"seed {seed}: every row recorded")
    res = _Results(work, cfg.goals.subgoal)

    for primitive in cfg.primitives:
        if primitive not in PRIMITIVES:
            raise InputError(f"unknown primitive '{primitive}'. Available: {', '.join(PRIMITIVES)}",
                             field="primitives", value=list(cfg.primitives))
    # each primitive's tuples, split once (every row's MSE reads them)
    splits = {p: {name: ds.of_primitive(p).part(name) for name in SPLITS} for p in ("grasp", *cfg.primitives)}
    for primitive in cfg.primitives:
        for name in SPLITS:
            if not len(splits[primitive][name]):
                raise InputError(f"the dataset has no {primitive} tuples in its {name} split", file=cfg.data,
                                 field="primitives", value=list(cfg.primitives))
    cases = world = None
    goal_runs = cfg.goals.runs if cfg.goal_experiment else 0
    todo = (any(not res.complete(s, r, goal_runs, cfg.keys(r)) for s in cfg.seeds for r in cfg.representations)
            or any(not res.complete(s, "-", goal_runs, cfg.keys("-")) for s in cfg.seeds))
    if cfg.goal_experiment and todo:  # a run that only rewrites the report needs no world
        from .evaluate import make_goal_cases
        from .grasp_data import make_world

        log(f"building {cfg.goals.runs} synthetic-goal cases at preset {cfg.goals.preset}")
        cases, world = make_goal_cases(cfg.goals, world_factory or make_world, collect=ds.config)

    def evaluate(seed: int, rep: str, key: str, policy, n_points: int, press=None) -> None:
        """MSE rows of ``key`` on its primitive's tuples; goal runs for a grasp key (``press``: the
        row's press policy, acting where a sub-goal is a flatten)."""
        from .evaluate import run_policy_on_case

        inputs = rep if rep != "-" else "cluster"  # Random reads no input; it gets the Cluster one
        is_press = key.startswith(PRESS_PREFIX)
        if (seed, rep, key) not in res.mse:
            row = {"seed": seed, "representation": rep, "model": key}
            for split in ("val", "test"):
                part = splits["press" if is_press else "grasp"][split]
                s, g = dataset_inputs(part, inputs, n_points, work / "cache")
                pred, target = from_frame(policy.predict(s, g), frame_anchors(inputs, part)), part.actions_normalized()
                if is_press:
                    pred, target = pred[:, :PRESS_DIMS], target[:, :PRESS_DIMS]
                row[f"{split}_mse"] = mse(pred, target)
                row[f"{split}_mse_dims"] = mse_per_dim(pred, target)
            res.add_mse(row)
        if cases is None or is_press:
            return
        for i, case in enumerate(cases):
            if (seed, rep, key, i) in res.goal:
                continue
            run = run_policy_on_case(policy, inputs, n_points, case, world, cfg.goals, seed=int(1000 * seed + i),
                                     press_policy=press)
            res.add_goal({"seed": seed, "representation": rep, "model": key, "run": i, **run})

    def evaluate_rules(seed: int) -> None:
        """The rules' reference row: no MSE (recorded as n/a), a goal run per case."""
        from .evaluate import run_rule_on_case

        if (seed, "-", RULE_KEY) not in res.mse:
            res.add_mse({"seed": seed, "representation": "-", "model": RULE_KEY, "val_mse": None,
                         "test_mse": None, "val_mse_dims": None, "test_mse_dims": None})
        for i, case in enumerate(cases or []):
            if (seed, "-", RULE_KEY, i) not in res.goal:
                res.add_goal({"seed": seed, "representation": "-", "model": RULE_KEY, "run": i,
                              **run_rule_on_case(case, world, cfg.goals, seed=int(1000 * seed + i))})

    for seed in cfg.seeds:
        torch.manual_seed(seed)
        for rep in cfg.representations:
            if res.complete(seed, rep, goal_runs, cfg.keys(rep)):
                log(f"seed {seed} {rep}: every row is recorded in {work}; not retrained")
                continue
            pols = _policies_for(cfg, ds, rep, seed, work, progress, log)
            for key in cfg.keys(rep):
                log(f"seed {seed} {rep}: evaluating {MODEL_LABELS[key]}")
                press = pols.get(PRESS_PREFIX + key, (None,))[0]
                evaluate(seed, rep, key, *pols[key], press=press)
        press_random = BASELINES.create("random", seed=10_000 + seed) if "press" in cfg.primitives else None
        evaluate(seed, "-", "random", BASELINES.create("random", seed=seed), 32, press=press_random)
        if press_random is not None:
            evaluate(seed, "-", PRESS_PREFIX + "random", BASELINES.create("random", seed=seed), 32)
        if RULE_KEY in cfg.keys("-"):
            evaluate_rules(seed)
    rows = aggregate(res, cfg)
    write_report(out, rows, cfg, res, ds, command=command, debug=debug, seconds=time.perf_counter() - t0,
                 fingerprint=fingerprint)
    return out


def dataset_fingerprint(ds) -> str:
    """A short hash of the dataset's episodes, selections, actions and clouds: two runs report on the
    same data exactly when their fingerprints agree."""
    import hashlib

    h = hashlib.sha256()
    for a in (ds.episode, ds.selected, ds.actions, ds.state_clusters, ds.next_clusters):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def _check_same_data(work: Path, ds, fp: str) -> None:
    """Recorded results are reused only on the data they were computed on: work/dataset.json holds the
    fingerprint ``fp`` of the first run's dataset, and a different dataset is refused (nothing is
    overwritten)."""
    path = work / "dataset.json"
    if path.exists():
        old = read_json(path).get("fingerprint")
        if old != fp:
            raise InputError(f"the work folder's results were computed on another dataset (fingerprint {old}, "
                             f"this one {fp}); use a new --work folder", file=str(path), field="fingerprint",
                             value=fp)
        return
    write_json(path, {"fingerprint": fp, "tuples": len(ds)})


TRAINING_KEYS = ("model", "knn_k", "pretrain", "actions")  # what the recorded rows were trained with


def _check_same_training(work: Path, cfg: Table1Config) -> None:
    """Recorded rows are reused only under the training config they were made with: work/training.json
    holds the first run's model, VINN k, pre-training and action configs (epochs included), and a run
    asking for others is refused (nothing is overwritten). The seeds, representations and the goal
    experiment may change: they choose which rows exist, not how a row is made."""
    now = {k: json_form(to_dict(getattr(cfg, k))) if k in ("pretrain", "actions") else getattr(cfg, k)
           for k in TRAINING_KEYS}
    path = work / "training.json"
    if not path.exists():
        write_json(path, now)
        return
    old = read_json(path)
    old = {k: old.get(k) for k in TRAINING_KEYS}
    for k in ("pretrain", "actions"):  # a field the record predates counts as its default
        if isinstance(old[k], dict):
            old[k] = with_defaults(old[k], type(getattr(cfg, k)))
    changed = changed_fields(old, now)
    if changed:
        k = changed[0]
        raise InputError(f"the work folder's rows were trained with {k}={dotted_get(old, k)!r}, this run asks for "
                         f"{dotted_get(now, k)!r}; use a new --work folder", file=str(path), field=k,
                         value=dotted_get(now, k))


def _mean_std(v: list[float]) -> tuple[float, float]:
    v = [x for x in v if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return float("nan"), float("nan")
    return float(np.mean(v)), float(np.std(v))


def aggregate(res: _Results, cfg: Table1Config) -> list[dict]:
    """One row per (representation, model) in the paper's order, Random last."""
    keys = [(rep, m) for rep in cfg.representations for m in cfg.keys(rep)] + [("-", m) for m in cfg.keys("-")]
    rows = []
    for rep, m in keys:
        mrows = [r for (s, rr, mm), r in res.mse.items() if rr == rep and mm == m and s in cfg.seeds]
        grows = [r for (s, rr, mm, _), r in res.goal.items() if rr == rep and mm == m and s in cfg.seeds]
        if not mrows:
            continue
        row = {"representation": REP_LABELS[rep], "model": MODEL_LABELS[m]}
        for k in ("val_mse", "test_mse"):
            row[k], row[f"{k}_std"] = _mean_std([r[k] for r in mrows])
        for k in ("cd", "emd", "hd"):
            row[k], row[f"{k}_std"] = _mean_std([r[k] for r in grows])
        row["moved_toward_goal"] = float(np.mean([r["moved"] for r in grows])) if grows else float("nan")
        dims = [r["test_mse_dims"] for r in mrows if r.get("test_mse_dims")]  # rows recorded before had none
        row["_test_mse_dims"] = np.mean(dims, axis=0).tolist() if dims else None
        row["_runs"] = len(grows)
        # by the primitive that acted (a press where the row's press model took a flatten sub-goal), and how
        # far the region came toward its sub-goal: its CD after over before (below 1: closer)
        for prim in ("grasp", "press"):
            pr = [r for r in grows if r.get("primitive", "grasp") == prim]
            row[f"_{prim}_runs"] = len(pr)
            row[f"_{prim}_moved"] = float(np.mean([r["moved"] for r in pr])) if pr else float("nan")
            row[f"_{prim}_cd_ratio"] = (float(np.median([r["region_cd_after"] / r["region_cd_before"] for r in pr]))
                                        if pr else float("nan"))
        ratios = [r["region_cd_after"] / r["region_cd_before"] for r in grows if r.get("region_cd_before")]
        row["_cd_ratio"] = float(np.median(ratios)) if ratios else float("nan")
        row["_clamped"] = int(sum(r.get("clamped", False) for r in grows))
        row["_no_contact"] = int(sum(not r.get("contact", True) for r in grows))
        rows.append(row)
    return rows


def _fmt(v: float, scale: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v / scale:.4f}"


def write_report(out: Path, rows: list[dict], cfg: Table1Config, res: _Results, ds, *, command, debug: bool,
                 seconds: float, fingerprint: str) -> None:
    """table1.csv (COLUMNS, SI units), table1.md (paper's scaling), config.json, raw results."""
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".table1.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    tmp.replace(out / "table1.csv")
    write_json(out / "config.json", {"config": to_dict(cfg), "command": command, "debug": debug,
                                     "dataset": {"path": cfg.data, "tuples": len(ds),
                                                 "fingerprint": fingerprint,
                                                 **{s: len(ds.part(s)) for s in ("train", "val", "test")},
                                                 "collect": to_dict(ds.config)}})
    write_json(out / "results.json", {"mse": list(res.mse.values()), "goal_runs": list(res.goal.values())})
    cmd = " ".join(shlex.quote(c) for c in command)
    lines = [
        "# Table 1: action model evaluations" + (" (DEBUG RUN: tiny model and data, not a result)" if debug else ""),
        "",
        f"Made by `{cmd}` in {seconds / 60:.1f} min. Dataset `{cfg.data}`: {len(ds)} tuples "
        f"(train {len(ds.part('train'))}, val {len(ds.part('val'))}, test {len(ds.part('test'))}; "
        f"test shapes unseen in training), preset `{ds.config.preset}`. Model `{cfg.model}`, seeds "
        f"{list(cfg.seeds)}. MSE on actions normalised to [-1, 1] (mean +- std over seeds); "
        + (f"synthetic goals ({'a hidden grasp' if cfg.goals.subgoal == 'grasp' else 'a modification'} makes "
           f"each sub-goal): {cfg.goals.runs} runs per model per seed at preset `{cfg.goals.preset}` on unseen "
           f"shapes {', '.join(cfg.goals.shapes)} (mean +- std over runs)." if cfg.goal_experiment
           else "the synthetic-goal experiment was not run (--no-goals)."),
        "",
        "| Representation | Model | Val. MSE (x1e-2) | Test MSE (x1e-2) | CD (x1e-3 m) | EMD (x1e-3 m) | HD (x1e-2 m) "
        "| moved toward goal |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['representation']} | {r['model']} | {_fmt(r['val_mse'], 1e-2)} +- {_fmt(r['val_mse_std'], 1e-2)} "
            f"| {_fmt(r['test_mse'], 1e-2)} +- {_fmt(r['test_mse_std'], 1e-2)} "
            f"| {_fmt(r['cd'], 1e-3)} +- {_fmt(r['cd_std'], 1e-3)} | {_fmt(r['emd'], 1e-3)} +- {_fmt(r['emd_std'], 1e-3)} "
            f"| {_fmt(r['hd'], 1e-2)} +- {_fmt(r['hd_std'], 1e-2)} | "
            + ("n/a" if math.isnan(r["moved_toward_goal"]) else f"{r['moved_toward_goal']:.2f}") + " |")
    rand = next((r for r in rows if r["model"] == "Random"), None)
    dmf = next((r for r in rows if r["representation"] == "Cluster" and r["model"] == "DM frozen"), None)
    lines += ["", "## Checks against the paper's claims", ""]
    if rand and dmf and dmf["test_mse"] > 0:
        lines.append(f"- Random / Cluster DM frozen test MSE: {rand['test_mse'] / dmf['test_mse']:.1f}x "
                     "(goal >= 40x; the paper: ~60x).")
    for rep in ("Full", "Flow"):
        o = next((r for r in rows if r["representation"] == rep and r["model"] == "DM frozen"), None)
        if dmf and o:
            lines.append(f"- Cluster vs {rep} DM frozen test MSE: {dmf['test_mse']:.4g} vs {o['test_mse']:.4g} "
                         f"({'Cluster better' if dmf['test_mse'] < o['test_mse'] else 'Cluster NOT better'}).")
    ctx = [r for r in rows if r["representation"] == "Context" and r["model"].startswith("DM")]
    if rand and ctx:
        best = min(ctx, key=lambda r: r["test_mse"])
        lines.append(f"- Context (whole clay in the selected cluster's frame; not in the paper): best "
                     f"{best['model']} test MSE {best['test_mse']:.4g}, Random / it {rand['test_mse'] / best['test_mse']:.1f}x.")
    if dmf and rand and not math.isnan(dmf["moved_toward_goal"]):
        nn = next((r for r in rows if r["representation"] == "Cluster" and r["model"] == "NN-greedy"), None)
        lines.append(f"- Moved toward the sub-goal: Cluster DM frozen {dmf['moved_toward_goal']:.2f}, "
                     f"NN-greedy {nn['moved_toward_goal']:.2f}, Random {rand['moved_toward_goal']:.2f}."
                     if nn else f"- Moved toward the sub-goal: DM frozen {dmf['moved_toward_goal']:.2f}, "
                     f"Random {rand['moved_toward_goal']:.2f}.")
    clamped = sum(r["_clamped"] for r in rows)
    no_contact = sum(r["_no_contact"] for r in rows)
    if any(r["_runs"] for r in rows):
        lines.append(f"- Executed grasps clamped to the world's limits: {clamped}; grasps that touched no clay: "
                     f"{no_contact} (of {sum(r['_runs'] for r in rows)} runs).")
    acted = [r for r in rows if r["_runs"]]
    if acted:
        num = lambda v, f="{:.2f}": "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f.format(v)  # noqa: E731
        lines += ["", "## Synthetic goals by the primitive that acted", "",
                  "Each run's region CD to its sub-goal after the action over before (median over runs; below 1: "
                  "closer; 0.6 = 40% closer), and the share of runs that moved it closer, for the runs a grasp "
                  "made and those a press made (a 'flatten' sub-goal, where the row has a press model).", "",
                  "| Representation | Model | runs | CD after / before | grasp runs | moved | CD ratio | press runs | moved | CD ratio |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in acted:
            lines.append(f"| {r['representation']} | {r['model']} | {r['_runs']} | {num(r['_cd_ratio'])} | "
                         f"{r['_grasp_runs']} | {num(r['_grasp_moved'])} | {num(r['_grasp_cd_ratio'])} | "
                         f"{r['_press_runs']} | {num(r['_press_moved'])} | {num(r['_press_cd_ratio'])} |")
    if any(r["_test_mse_dims"] for r in rows):
        lines += ["", "## Test MSE per action dimension (x1e-2, mean over seeds)", "",
                  "Which parts of the grasp each model recovers; for uniform random actions each is about 33 + "
                  "the square of the dimension's mean action.", "",
                  "| Representation | Model | " + " | ".join(ACTION_KEYS) + " |",
                  "| --- | --- |" + " --- |" * len(ACTION_KEYS)]
        for r in rows:
            if r["_test_mse_dims"]:
                dims = list(r["_test_mse_dims"]) + [None] * (len(ACTION_KEYS) - len(r["_test_mse_dims"]))
                lines.append(f"| {r['representation']} | {r['model']} | "
                             + " | ".join(_fmt(v, 1e-2) for v in dims) + " |")
    lines += ["", "Columns of table1.csv are in SI units (metres); this page scales them as the paper does.", ""]
    (out / "table1.md").write_text("\n".join(lines))
