"""`sculpt train collect|pretrain|actions|evaluate|table1|changes|identifiability|reach`: the grasp dataset and the action model.

Every command writes its full config next to its output; long ones show a progress bar and resume
(collect always; pretrain/actions with --resume; table1 reuses what its work folder holds).
--debug shrinks any run to a few steps on tiny data.
"""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.cli.options import add_world_options

# pipeline.action_model.representation.REPRESENTATIONS, spelled out: importing it loads torch (a test
# keeps the two equal)
REPRESENTATION_CHOICES = ("cluster", "full", "flow", "context")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="JSON file with the run config (locked keys)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (dotted for nested keys); repeatable")
    p.add_argument("--debug", action="store_true", help="shrink the run to a few steps on tiny data")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: the machine is shared)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="grasp dataset, pre-training, action model, Table 1")
    tsub = p.add_subparsers(dest="train_command", metavar="STEP")
    tsub.required = True

    c = tsub.add_parser("collect", help="collect (state, action, next state) tuples in the clay world (resumable)")
    add_world_options(c)
    c.add_argument("--n", type=int, default=1000, help="tuples wanted (default 1000)")
    c.add_argument("--out", required=True, help="dataset folder (shards/, collect.json)")
    c.add_argument("--executor", choices=("inline", "local", "ray"), default="inline",
                   help="inline: in this process, one episode after another (default); local: --workers "
                        "processes; ray: Ray tasks, --workers at a time on a local Ray")
    c.add_argument("--workers", type=int, default=2, help="local: processes; ray: tasks at once (default 2)")
    c.add_argument("--part", default="0/1", metavar="I/N",
                   help="take only episodes e with e %% N == I, so N processes can fill one folder (default 0/1)")
    c.add_argument("--grasps-per-shape", type=int, default=None, help="grasps per built shape (default 4)")
    _add_common(c)
    c.set_defaults(func=_collect)

    pr = tsub.add_parser("pretrain", help="pre-train the embedding on synthetic modification pairs")
    pr.add_argument("--data", default=None, help="grasp dataset folder (base clouds from its train split)")
    pr.add_argument("--out", required=True, help="run folder (config.json, metrics.jsonl, best.pt, last.pt)")
    pr.add_argument("--model", default=None, help="architecture name (see `sculpt train models`) or JSON path")
    pr.add_argument("--representation", choices=REPRESENTATION_CHOICES, default=None)
    pr.add_argument("--seed", type=int, default=None)
    pr.add_argument("--resume", action="store_true", help="continue the run in --out")
    _add_common(pr)
    pr.set_defaults(func=_pretrain)

    a = tsub.add_parser("actions", help="train the action MLP (DM frozen / unfrozen / end-to-end)")
    a.add_argument("--data", default=None, help="grasp dataset folder")
    a.add_argument("--out", required=True, help="run folder")
    a.add_argument("--mode", choices=("frozen", "unfrozen", "end_to_end"), default=None)
    a.add_argument("--pretrained", default=None, help="pre-training checkpoint (best.pt) for frozen/unfrozen")
    a.add_argument("--model", default=None, help="architecture for end_to_end")
    a.add_argument("--representation", choices=REPRESENTATION_CHOICES, default=None)
    a.add_argument("--seed", type=int, default=None)
    a.add_argument("--resume", action="store_true", help="continue the run in --out")
    _add_common(a)
    a.set_defaults(func=_actions)

    e = tsub.add_parser("evaluate", help="val/test MSE of a trained action checkpoint (prints JSON)")
    e.add_argument("--checkpoint", required=True, help="best.pt of an actions run")
    e.add_argument("--data", required=True, help="grasp dataset folder")
    e.add_argument("--threads", type=int, default=1)
    e.set_defaults(func=_evaluate)

    t = tsub.add_parser("table1", help="every row of the paper's Table 1 -> reports/table1/")
    t.add_argument("--data", default=None, help="grasp dataset folder")
    t.add_argument("--out", default=None, help="report folder (default reports/table1)")
    t.add_argument("--work", default=None, help="checkpoints and raw results (default runs/table1)")
    t.add_argument("--model", default=None, help="architecture of the DMs (default dm-small)")
    t.add_argument("--no-goals", action="store_true", help="skip the synthetic-goal experiment (no world)")
    t.add_argument("--executor", choices=("inline", "local", "ray"), default="inline",
                   help="inline: the seeds one after another in this process (default); local / ray: each seed "
                        "as its own task, --workers at once, then the report from what they recorded")
    t.add_argument("--workers", type=int, default=2, help="local / ray: seeds trained at once (default 2)")
    _add_common(t)
    t.set_defaults(func=_table1)

    i = tsub.add_parser("identifiability", help="how well a grasp set's clouds determine the grasp, no learning "
                                               "(a reference for Table 1; prints JSON)")
    i.add_argument("--data", required=True, help="grasp dataset folder")
    i.add_argument("--split", choices=("train", "val", "test", "all"), default="all")
    i.add_argument("--every", type=int, default=1, help="assess every N-th tuple (default 1: all)")
    i.add_argument("--kind", choices=("grasp", "large", "small"), default="grasp",
                   help="which grasps: every grasp (default; presses are not grasps), or only the large or small ones")
    i.add_argument("--view", choices=("clay", "cluster", "region"), default="clay",
                   help="what the estimates read: the whole clay (default), the selected cluster and its "
                        "re-perceived region (the Cluster representation's clouds), or the same clay region after")
    i.add_argument("--results", default=None, help="a Table 1 results.json: adds the ratio to Random's test MSE the "
                                                   "reference would support with that table's learned x, y, z")
    i.add_argument("--representation", choices=REPRESENTATION_CHOICES, default="cluster",
                   help="whose DM frozen x, y, z MSEs --results lends (default cluster)")
    i.set_defaults(func=_identifiability)

    ch = tsub.add_parser("changes", help="how much a dataset's steps change the clay beside how much sub-goals "
                                         "ask for (prints JSON; writes changes.json and changes.png)")
    ch.add_argument("--data", required=True, help="grasp dataset folder")
    ch.add_argument("--trials", nargs="*", default=[], help="trial directories whose sub-goals to add")
    ch.add_argument("--out", default=None, help="folder for changes.json and changes.png (default: --data)")
    ch.add_argument("--config", default=None, help="JSON file with the ChangesConfig")
    ch.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ch.set_defaults(func=_changes)

    r = tsub.add_parser("reach", help="did trials' refinement actions move their clusters toward the reasoner's "
                                      "sub-goals; with --search, the best one action could do (writes reach.json)")
    r.add_argument("trials", nargs="+", help="trial directories")
    r.add_argument("--out", required=True, help="folder for reach.json, reach.md (and search/, search.json)")
    r.add_argument("--search", action="store_true", help="replay each trial and try a grid of single actions at "
                                                         "every refinement step (minutes per trial; resumable)")
    r.add_argument("--config", default=None, help="JSON file with the SearchConfig")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_reach)

    m = tsub.add_parser("models", help="list the action model architectures")
    m.set_defaults(func=_models)


def _config(cls, args, explicit: dict):
    from pipeline.common.config import from_dict, load_json_config, merge, parse_override

    cfg = load_json_config(cls, args.config) if args.config else from_dict(cls, {})
    over = {k: v for k, v in explicit.items() if v is not None}
    over.update(dict(parse_override(o) for o in args.overrides))
    return merge(cfg, over)


def _torch(args) -> None:
    import torch

    torch.set_num_threads(max(1, int(args.threads)))


def _collect(args) -> int:
    from pipeline.action_model.grasp_data import CollectConfig, collect
    from pipeline.common.errors import InputError

    cfg = _config(CollectConfig, args, {"preset": args.preset, "n": args.n, "seed": args.seed,
                                        "grasps_per_shape": args.grasps_per_shape})
    if args.debug:
        from dataclasses import replace

        cfg = replace(cfg, preset="ci", n=min(cfg.n, 4), grasps_per_shape=2, random_cells=(3, 5))
    if args.workers < 1:
        raise InputError("--workers must be 1 or more", value=args.workers)
    try:
        part = tuple(int(v) for v in args.part.split("/"))
        assert len(part) == 2
    except (ValueError, AssertionError):
        raise InputError("--part must be I/N, e.g. 0/2", value=args.part) from None
    summary = collect(cfg, args.out, executor=args.executor, workers=args.workers, progress=not args.quiet,
                      command=["sculpt", *sys.argv[1:]], part=part)
    print(json.dumps(summary))
    return 0


def _pretrain(args) -> int:
    from pipeline.action_model.train import PretrainConfig, pretrain

    _torch(args)
    cfg = _config(PretrainConfig, args, {"data": args.data, "model": args.model,
                                         "representation": args.representation, "seed": args.seed})
    best = pretrain(cfg, args.out, resume=args.resume, debug=args.debug, progress=not args.quiet)
    print(json.dumps({"checkpoint": str(best)}))
    return 0


def _actions(args) -> int:
    from pipeline.action_model.train import ActionConfig, train_actions

    _torch(args)
    cfg = _config(ActionConfig, args, {"data": args.data, "mode": args.mode, "pretrained": args.pretrained,
                                       "model": args.model, "representation": args.representation,
                                       "seed": args.seed})
    best = train_actions(cfg, args.out, resume=args.resume, debug=args.debug, progress=not args.quiet)
    print(json.dumps({"checkpoint": str(best)}))
    return 0


def _evaluate(args) -> int:
    from pipeline.action_model.evaluate import mse
    from pipeline.action_model.grasp_data import PRESS_DIMS, load_dataset
    from pipeline.action_model.policy import DirectPolicy, checkpoint_goals, checkpoint_primitive
    from pipeline.world.base import ACTION_KEYS
    from pipeline.action_model.representation import frame_anchors, from_frame
    from pipeline.action_model.train import dataset_inputs

    _torch(args)
    pol = DirectPolicy.from_checkpoint(args.checkpoint)
    primitive = checkpoint_primitive(args.checkpoint)
    ds = load_dataset(args.data).of_primitive(primitive)
    # measured on the form of goal the model was trained for (a relabeled press model: the flatten sub-goals)
    goals = checkpoint_goals(args.checkpoint)
    if goals != "observed":
        from pipeline.action_model.relabel import as_flatten_subgoals

        ds = as_flatten_subgoals(ds)
    dims = PRESS_DIMS if primitive == "press" else len(ACTION_KEYS)
    out = {"checkpoint": args.checkpoint, "representation": pol.representation, "primitive": primitive,
           "goals": goals}
    for split in ("train", "val", "test"):
        part = ds.part(split)
        s, g = dataset_inputs(part, pol.representation, pol.model.cfg.n_points)
        pred = from_frame(pol.predict(s, g), frame_anchors(pol.representation, part))
        out[f"{split}_mse"] = mse(pred[:, :dims], part.actions_normalized()[:, :dims]) if len(part) else None
        out[f"{split}_n"] = len(part)
    print(json.dumps(out))
    return 0


def _table1(args) -> int:
    from pipeline.action_model.table1 import Table1Config, run_table1

    _torch(args)
    cfg = _config(Table1Config, args, {"data": args.data, "out": args.out, "work": args.work, "model": args.model,
                                       "goal_experiment": False if args.no_goals else None})
    out = run_table1(cfg, debug=args.debug, progress=not args.quiet, command=["sculpt", *sys.argv[1:]],
                     executor=args.executor, workers=max(1, args.workers))
    print(json.dumps({"report": str(out / "table1.md"), "csv": str(out / "table1.csv")}))
    return 0


def _changes(args) -> int:
    from pathlib import Path

    from pipeline.action_model.changes import ChangesConfig, compare, plot_changes
    from pipeline.action_model.grasp_data import load_dataset
    from pipeline.common.io import write_json

    cfg = _config(ChangesConfig, args, {})
    ds = load_dataset(args.data)
    report, raw = compare(ds, cfg, args.trials)
    out = Path(args.out or args.data)
    report.update(data=str(args.data), trials=[str(t) for t in args.trials], command=["sculpt", *sys.argv[1:]])
    write_json(out / "changes.json", report)
    plot_changes(raw, out / "changes.png", cfg.bins)
    print(json.dumps(report))
    return 0


def _reach(args) -> int:
    from pathlib import Path

    from pipeline.action_model.reach import summarize_reach, trial_reach
    from pipeline.action_model.reach_report import reach_markdown
    from pipeline.action_model.reach_search import SearchConfig, search_trials
    from pipeline.common.io import write_json

    out = Path(args.out)
    records = [r for t in args.trials for r in trial_reach(t)]
    report = {"trials": [str(t) for t in args.trials], "command": ["sculpt", *sys.argv[1:]],
              "summary": summarize_reach(records), "records": records}
    if args.search:
        cfg = _config(SearchConfig, args, {})
        report["search"] = search_trials(list(args.trials), out, cfg, progress=not args.quiet)["summary"]
    write_json(out / "reach.json", report)
    (out / "reach.md").write_text(reach_markdown(report))
    print(json.dumps({k: report[k] for k in ("summary", "search") if k in report}))
    return 0


def _identifiability(args) -> int:
    from dataclasses import asdict

    from pipeline.action_model.grasp_data import load_dataset
    from pipeline.action_model.identifiability import assess
    from pipeline.common.errors import InputError

    if args.every < 1:
        raise InputError("--every must be at least 1", field="every", value=args.every)
    ds = load_dataset(args.data).of_primitive("grasp")
    if args.kind != "grasp":
        ds = ds.subset(ds.kind == args.kind)
    if args.split != "all":
        ds = ds.part(args.split)
    if not len(ds):
        raise InputError(f"the dataset has no {args.kind} tuples in split '{args.split}'", file=args.data,
                         field="split", value=args.split)
    ref = assess(ds, every=args.every, view=args.view)
    out = {"data": args.data, "split": args.split, "kind": args.kind, **asdict(ref)}
    if args.results:
        out.update(_reachable_from_results(args.results, args.representation, ref))
    print(json.dumps(out))
    return 0


def _reachable_from_results(path: str, representation: str, ref) -> dict:
    """The reachable ratio (identifiability.reachable_ratio) with a Table 1 results.json's Random test MSE and
    its ``representation`` DM frozen grasp rows' x, y, z test MSEs (means over seeds)."""
    import numpy as np

    from pipeline.action_model.identifiability import reachable_ratio
    from pipeline.common.errors import InputError
    from pipeline.common.io import read_json

    data = read_json(path)
    rows = data.get("mse") if isinstance(data, dict) else None
    if not isinstance(rows, list):
        raise InputError("a Table 1 results.json holds its rows under 'mse'", file=path, field="mse")
    random = [r["test_mse"] for r in rows if r.get("model") == "random"]
    frozen = [r["test_mse_dims"][:3] for r in rows
              if r.get("model") == "frozen" and r.get("representation") == representation]
    if not random or not frozen:
        raise InputError(f"no Random or {representation} DM frozen grasp row", file=path, field="mse",
                         value=representation)
    xyz = tuple(float(v) for v in np.mean(frozen, axis=0))
    return {"results": path, "representation": representation, "random_test_mse": float(np.mean(random)),
            "learned_xyz_mse": list(xyz), "reachable_ratio": reachable_ratio(float(np.mean(random)), xyz, ref)}


def _models(args) -> int:
    from pipeline.action_model.model import list_models, model_config
    from pipeline.common.config import to_dict

    for name in list_models():
        c = to_dict(model_config(name))
        print(f"{name}: n_points={c['n_points']} features={c['local_dim']}+{c['global_dim']} "
              f"attn_dim={c['attn_dim']} latent={c['latent_dim']} shared_weights={c['shared_weights']}")
    return 0
