"""`sculpt run` (one pipeline trial), `sculpt oracle` (one oracle-sculptor trial), `sculpt trials` (many),
`sculpt import` (recorded captures into a trial directory)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.common.errors import InputError
from pipeline.runner.batch import BatchConfig
from pipeline.runner.config import GRASP_SOURCES, PRESS_SOURCES, TrialConfig

from .options import add_world_options


# The grasp model shipped with the package (a small cluster DM-frozen model trained at the ci preset;
# pipeline/action_model/checkpoints/README.md says how it was made and how well it does).
DEFAULT_ACTION_MODEL = str(Path(__file__).resolve().parents[1] / "action_model" / "checkpoints"
                           / "cluster-dm-frozen-ci.pt")


def default_action_model() -> str | None:
    """The checkpoint a pipeline trial uses when none is named: $CLAYSCULPT_ACTION_MODEL, else the
    packaged DEFAULT_ACTION_MODEL when that file exists, else None."""
    import os

    env = os.environ.get("CLAYSCULPT_ACTION_MODEL")
    if env:
        return env
    return DEFAULT_ACTION_MODEL if Path(DEFAULT_ACTION_MODEL).is_file() else None


# The press model shipped with the package, where one is (pipeline/action_model/checkpoints/README.md).
DEFAULT_PRESS_MODEL = str(Path(DEFAULT_ACTION_MODEL).with_name("press-ci.pt"))


def default_press_model() -> str | None:
    """The press checkpoint a pipeline trial's press_source 'model'/'model_and_rule' uses when none is named:
    $CLAYSCULPT_PRESS_MODEL, else the packaged DEFAULT_PRESS_MODEL when that file exists, else None."""
    import os

    env = os.environ.get("CLAYSCULPT_PRESS_MODEL")
    if env:
        return env
    return DEFAULT_PRESS_MODEL if Path(DEFAULT_PRESS_MODEL).is_file() else None


def _add_config_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="a TrialConfig as JSON (or a trial.json: its 'config'); "
                                                    "precedence: defaults < --config < flags < --set")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any TrialConfig field, e.g. max_failed_subgoals=3 or oracle_min_gain=0.001 "
                        "(value parsed as JSON); repeatable; wins over the flags")


def _add_trial_options(p: argparse.ArgumentParser, *, pipeline: bool, oracle: bool, single: bool) -> None:
    """The flags of a trial's config. Each defaults to None (not given): the value comes from --config or
    TrialConfig, whose default the help names (each default is written once, in TrialConfig)."""
    d = TrialConfig()
    if single:
        p.add_argument("--prompt", help="the text goal, e.g. 'X' or 'a tall line'")
        p.add_argument("--out", help="trial directory to write (must not already hold a trial)")
        p.add_argument("--resume", metavar="DIR", help="continue the trial in DIR with its own config")
        add_world_options(p, default_preset=None, default_seed=None)
    else:
        p.add_argument("--preset", help=f"world preset of every trial: ci, default or fine (default {d.preset})")
    p.add_argument("--world", action="append", default=[], metavar="KEY=VALUE",
                   help="world preset override, e.g. placement_error=0.002 or material.yield_stress=2000; repeatable")
    p.add_argument("--world-backend", metavar="NAME",
                   help=f"the clay world by registry name (default '{d.world_backend}', the simulator; a robot "
                        "registers its own)")
    p.add_argument("--prior", help=f"text-to-shape prior: templates or point_e (default {d.prior})")
    p.add_argument("--nearest", action="store_const", const=True, default=None,
                   help="sculpt the template library's nearest shape where the prompt matches none well enough "
                        "(without it such a prompt is refused, naming the nearest)")
    if single:
        p.add_argument("--goal", metavar="FILE", help="a goal cloud (.ply, .npy, or .npz with 'points'; metres, "
                                                     "table at z = 0) for goal.ply instead of the smooth goal")
    p.add_argument("--max-refine-steps", type=int,
                   help=f"refinement actions (grasps, presses) at most (default {d.max_refine_steps})")
    if pipeline:
        p.add_argument("--llm", help=f"reasoner: rule (offline default), openai, gemini, gguf, replay (default {d.llm})")
        p.add_argument("--llm-option", action="append", default=[], metavar="KEY=VALUE",
                       help="backend option, e.g. base_url=http://127.0.0.1:8080/v1 or model=...; repeatable")
        p.add_argument("--fallback", choices=("rule",), default=None,
                       help="where the LLM stops answering mid-trial, let the rule-based reasoner answer (recorded); "
                            "without it the trial fails with the reason")
        p.add_argument("--action-model", metavar="CKPT",
                       help="grasp model checkpoint from `sculpt train actions` (default: $CLAYSCULPT_ACTION_MODEL, "
                            "else the packaged ci-preset model pipeline/action_model/checkpoints/cluster-dm-frozen-ci.pt)")
        p.add_argument("--grasps", choices=GRASP_SOURCES,
                       help="refinement grasps from the action 'model', the geometric 'rule' "
                            "(pipeline.subgoal.grasp_rule, the baseline a model is measured against), or "
                            f"'model_or_rule': the model's, the rule's where the grasp check rejects it (default "
                            f"{d.grasps})")
        p.add_argument("--press-source", choices=PRESS_SOURCES,
                       help="refinement presses from the geometric 'rule' (pipeline.subgoal.press_rule), a learned "
                            "press 'model' (--press-model), or 'model_and_rule': both as candidates for the effect "
                            f"model (default {d.press_source})")
        p.add_argument("--press-model", metavar="CKPT",
                       help="press model checkpoint (`sculpt train actions --set primitive=press`)")
    if oracle:
        p.add_argument("--candidates", type=int,
                       help=f"oracle: candidate grasps tried per refinement step (default {d.oracle_candidates})")
        p.add_argument("--presses", type=int,
                       help=f"oracle: candidate presses tried per refinement step (default {d.oracle_presses})")
    _add_config_options(p)


def trial_config_from_args(args: argparse.Namespace, **fixed) -> TrialConfig:
    """The TrialConfig of a command line: defaults < --config < flags < --set. ``fixed`` fields (the source
    of `sculpt run` / `sculpt oracle`) are the command's: a --config or --set that says otherwise is an error."""
    from dataclasses import replace

    from pipeline.common.config import layered, merge, parse_override

    g = lambda name: getattr(args, name, None)  # noqa: E731 - a flag this command lacks is a flag not given
    flags = {"prompt": g("prompt"), "seed": g("seed"), "preset": g("preset"), "world_backend": g("world_backend"),
             "prior": g("prior"), "nearest": g("nearest"), "goal_file": g("goal"),
             "max_refine_steps": g("max_refine_steps"), "llm": g("llm"), "llm_fallback": g("fallback"),
             "action_model": g("action_model"), "grasps": g("grasps"), "oracle_candidates": g("candidates"),
             "oracle_presses": g("presses"), "press_source": g("press_source"), "press_model": g("press_model")}
    cfg = layered(TrialConfig, config_file=args.config, flags=flags, section="config")
    # the repeatable KEY=VALUE options add keys to the file's dicts
    cfg = replace(cfg, world={**cfg.world, **dict(parse_override(o) for o in g("world") or [])},
                  llm_options={**cfg.llm_options, **dict(parse_override(o) for o in g("llm_option") or [])})
    cfg = merge(cfg, dict(parse_override(s) for s in args.set), source="--set")
    default = TrialConfig()
    for name, value in fixed.items():
        given = getattr(cfg, name)
        if given != getattr(default, name) and given != value:
            raise InputError(f"this command makes {name} {value!r} trials; the config says {given!r}",
                             field=name, value=given)
    cfg = replace(cfg, **fixed)
    if cfg.source == "pipeline" and cfg.action_model is None and cfg.max_refine_steps > 0:
        cfg = replace(cfg, action_model=default_action_model())
    if cfg.source == "pipeline" and cfg.press_source != "rule" and cfg.press_model is None and cfg.max_refine_steps > 0:
        cfg = replace(cfg, press_model=default_press_model())
    return cfg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="one text-to-3D trial in the clay world (plan, place, refine)")
    _add_trial_options(p, pipeline=True, oracle=False, single=True)
    p.set_defaults(func=_run, source="pipeline")
    o = sub.add_parser("oracle", help="one trial of the oracle sculptor (explicit 3D goal, grasp search)")
    _add_trial_options(o, pipeline=False, oracle=True, single=True)
    o.set_defaults(func=_run, source="oracle")
    t = sub.add_parser("trials", help="many trials: prompts x seeds x sources, on local processes or Ray")
    t.add_argument("--prompt", action="append", default=[], help="a prompt of the grid; repeatable")
    t.add_argument("--seeds", default="0", help="seeds of the grid: 0,1,2 or 0-3 (default 0)")
    t.add_argument("--sources", default="pipeline", help="sources of the grid: pipeline, oracle or both "
                                                          "comma-separated (default pipeline)")
    t.add_argument("--file", metavar="F", help="trials from a .json or .csv with rows prompt, seed, source "
                                               "(instead of the grid)")
    t.add_argument("--out", required=True, help="batch folder: one trial folder per trial, summary.csv, trials.json")
    t.add_argument("--executor", default="local", help="trial executor: inline (this process), local (processes, default) or ray")
    t.add_argument("--workers", type=int, default=None,
                   help="trials at once (local: default 1; ray: default every CPU Ray has)")
    t.add_argument("--trials-per-worker", type=int, default=BatchConfig.trials_per_worker,
                   help=f"trials a worker process runs before it is replaced (default {BatchConfig.trials_per_worker}; "
                        "1: a fresh process each)")
    t.add_argument("--address", help="ray: address of a running Ray cluster (default: start a local Ray)")
    _add_trial_options(t, pipeline=True, oracle=True, single=False)  # the template every trial is made from
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=_trials)
    i = sub.add_parser("import", help="recorded captures of a real sculptor or robot into a trial directory")
    i.add_argument("src", help="folder with one subfolder per step (cloud .ply/.pcd, view_<camera>_<px>.png, "
                               "action.json) and an optional final/")
    i.add_argument("--out", required=True, help="trial directory to write")
    i.add_argument("--prompt", help="the text goal the sculptor was given (not needed with --resume)")
    i.add_argument("--source", default="human", help="label of the trial in analysis (default human)")
    i.add_argument("--seed", type=int, default=0, help="seed of perception's sampling (default 0)")
    i.add_argument("--resume", action="store_true", help="continue an import into --out that was cut short")
    i.set_defaults(func=_import)


def _config_from_args(args: argparse.Namespace) -> TrialConfig:
    cfg = trial_config_from_args(args, source=args.source)
    if not cfg.prompt:
        raise InputError("--prompt is required (or --resume DIR)")
    return cfg


def _run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from pipeline.runner.trial import config_of_trial, run_trial

    console = Console(stderr=True)
    if args.resume:
        out = Path(args.resume)
        cfg = config_of_trial(out)
        resume = True
    else:
        if not args.out:
            raise InputError("--out DIR is required")
        out, cfg, resume = Path(args.out), _config_from_args(args), False

    def on_step(i: int, info: dict) -> None:
        console.print(f"step {i:04d} {info['kind']}")

    with console.status(f"sculpting '{cfg.prompt}' ({cfg.source}, preset {cfg.preset}) into {out}"):
        meta = run_trial(cfg, out, resume=resume, on_step=on_step)
    status = meta.get("status")
    if status != "done":
        print(f"sculpt {args.command}: trial {out} {status}: {meta.get('reason')}", file=sys.stderr)
        return 1
    console.print(f"trial {out}: done in {sum(meta.get('timings', {}).values()):.1f} s")
    return 0


def _trials(args: argparse.Namespace) -> int:
    from pipeline.runner.batch import grid, parse_seeds, print_summary, read_trial_file, run_batch

    if args.file and args.prompt:
        raise InputError("give either --file or --prompt, not both")
    if args.file:
        specs = read_trial_file(args.file)
    else:
        sources = [s.strip() for s in args.sources.split(",") if s.strip()]
        specs = grid(args.prompt, parse_seeds(args.seeds), sources)
    workers = args.workers if args.workers is not None else (0 if args.executor == "ray" else 1)
    cfg = BatchConfig(trials=specs, trial=trial_config_from_args(args), executor=args.executor, workers=workers,
                      trials_per_worker=args.trials_per_worker, address=args.address)
    t = cfg.trial
    from pipeline.runner.sculptors import traits

    cfg.validate()  # every trial's config (an unknown source names the sculptors) before anything runs
    if any(traits(s.source).uses_llm for s in cfg.trials):  # before any world runs
        from pipeline.llm import preflight

        preflight(t.llm, **t.llm_options)
    from pipeline.prior import check_prompt
    from pipeline.runner.trial import needs_template

    for spec in cfg.trials:  # a prompt the library has no shape for stops the batch before any world runs
        if needs_template(cfg.trial_config(spec)):
            check_prompt(spec.prompt, t.prior, t.nearest)
    rows = run_batch(cfg, args.out, progress=not args.no_progress, command=sys.argv)
    print_summary(rows)
    return 0 if all(r["status"] == "done" for r in rows) else 1


def _import(args: argparse.Namespace) -> int:
    from rich.console import Console

    from pipeline.runner.importer import ImportConfig, import_captures

    if args.resume:
        from pipeline.common.config import from_dict
        from pipeline.common.io import read_json
        from pipeline.trial import layout

        trial_json = Path(args.out) / layout.TRIAL_JSON
        if not trial_json.exists():
            raise InputError("holds no trial.json to resume", file=str(args.out))
        cfg = from_dict(ImportConfig, read_json(trial_json).get("config", {}), source=str(trial_json))
    else:
        cfg = ImportConfig(src=args.src, prompt=args.prompt or "", source=args.source, seed=args.seed)
    command = ["sculpt", "import", str(cfg.src), "--out", str(args.out), "--prompt", cfg.prompt,
               "--source", cfg.source, "--seed", str(cfg.seed)]  # what re-makes this trial
    meta = import_captures(cfg, args.out, resume=args.resume, command=command)
    Console(stderr=True).print(f"imported {args.src} into {args.out}: {len(list((Path(args.out) / 'steps').iterdir()))} "
                               f"steps, source {meta['source']}")
    return 0
