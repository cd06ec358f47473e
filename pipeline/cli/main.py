"""Entry point of `sculpt`. Each subcommand group lives in its own module with ``register(subparsers)``.

Heavy libraries (torch, taichi, streamlit) are imported inside the handlers, so ``sculpt --help``
stays fast. Bad input (``InputError``) exits with status 2 and a one-line reason on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pipeline.common.errors import InputError
from pipeline.llm.guard import BackendUnavailable

# Modules that add subcommands, in the order they appear in --help.
COMMAND_MODULES = (
    "pipeline.cli.run_cmd",      # run, trials, oracle, import
    "pipeline.cli.plan_cmd",     # plan
    "pipeline.cli.prior_cmd",    # prior list, prior calibrate
    "pipeline.cli.world_cmd",    # world demo
    "pipeline.cli.train_cmd",    # train
    "evaluation.cli",            # score, plot
    "survey_app.cli",            # survey
    "analysis.cli",              # stats, report
    "bench.cli",                 # bench
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sculpt",
        description="Text-to-3D clay sculpting: trials in the clay world, scores, survey, statistics.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # this group is not built yet: no subcommand, rather than a fake one
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except InputError as e:
        print(f"sculpt {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BackendUnavailable as e:  # an LLM that was asked for stopped answering, and no fallback was asked for
        print(f"sculpt {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sculpt {args.command}: interrupted; re-run with --resume where the command has it", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
