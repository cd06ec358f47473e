"""`sculpt plan`: print the soft segment plan (a trial's plan.json) for a prompt, without the world.

stdout carries only the plan JSON; progress and errors go to stderr.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="print the soft segment plan (Algorithm 1) for a prompt as JSON")
    p.add_argument("--prompt", required=True, help="the text shape goal, e.g. 'a tall line'")
    p.add_argument("--llm", default="rule",
                   help="reasoner: rule (rule-based, not an LLM; default), openai, gemini, gguf, replay")
    p.add_argument("--llm-option", action="append", default=[], metavar="KEY=VALUE",
                   help="backend option, repeatable (e.g. base_url=http://127.0.0.1:8080/v1, model=..., "
                        "cache_dir=replies/, max_retries=2); values parse as JSON when they can")
    p.add_argument("--prior", default="templates", help="shape prior: templates (default) or point_e")
    p.add_argument("--nearest", action="store_true",
                   help="plan the template library's nearest shape where the prompt matches none well enough "
                        "(without it such a prompt is refused with exit 2, naming the nearest)")
    p.add_argument("--fallback", choices=("rule",), default=None,
                   help="where the LLM stops answering, let the rule-based reasoner answer (recorded); "
                        "without it the command fails with the reason")
    p.add_argument("--seed", type=int, default=0, help="seed for every random choice (default 0)")
    p.add_argument("--max-iterations", type=int, default=20, help="iteration cap of Algorithm 1 (default 20)")
    p.add_argument("--out", default=None, help="also write the plan to this file (plan.json)")
    p.add_argument("--log", default=None, help="append every LLM request/reply and planner decision to this JSON-lines file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.common.config import parse_override
    from pipeline.common.errors import InputError
    from pipeline.common.io import append_jsonl, dumps, write_json
    from pipeline.llm import make_backend
    from pipeline.planner import PlannerConfig, plan
    from pipeline.prior import PRIORS

    options = dict(parse_override(o) for o in args.llm_option)
    PRIORS.get(args.prior)  # unknown names fail here, listing the valid ones
    if args.llm == "rule":
        options.setdefault("prior", args.prior)
        options.setdefault("seed", args.seed)
    from pipeline.llm import preflight

    preflight(args.llm, **options)  # no key, no server, no model file: exit 2 at once
    try:
        backend = make_backend(args.llm, **options)
    except (TypeError, ValueError) as e:
        raise InputError(f"bad option for LLM backend '{args.llm}': {e}", field="--llm-option") from None
    from pipeline.llm.guard import guarded

    backend = guarded(backend, args.fallback, prior=args.prior, seed=args.seed)
    cfg = PlannerConfig(max_iterations=args.max_iterations, prior=args.prior, seed=args.seed, nearest=args.nearest)

    log = None
    if args.log:
        log_path = Path(args.log)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        if not log_path.parent.is_dir():
            raise InputError("log folder cannot be made", file=str(log_path))

        def log(record: dict) -> None:
            import time
            kind = "planner" if record.get("type") == "planner" else "llm"
            append_jsonl(log_path, {"time": time.time(), "kind": kind, **record})

    result = plan(args.prompt, backend, cfg, log=log)
    result["config"] = {**result["config"], "llm": args.llm, "llm_options": options, "fallback": args.fallback,
                        "command": "sculpt plan"}
    if args.out:
        write_json(args.out, result)
    print(f"plan: {len(result['cells'])} cells, stopped by {result['stopped']}, "
          f"{backend.calls} reasoner call(s), {result['seconds']:.2f} s", file=sys.stderr)
    sys.stdout.write(dumps(result, indent=2) + "\n")
    return 0
