"""`sculpt prior list` (the template library) and `sculpt prior calibrate` (the match threshold's
precision and recall on the calibration prompts, and the everyday prompts' outcome)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("prior", help="the text-to-shape prior's template library and its match threshold")
    psub = p.add_subparsers(dest="prior_command", metavar="PRIOR_COMMAND")
    psub.required = True
    ls = psub.add_parser("list", help="every template: name, aliases, description")
    ls.set_defaults(func=_list)
    sh = psub.add_parser("sheet", help="a PNG of every template's ball occupancy (iso above top view)")
    sh.add_argument("--out", required=True, help="PNG file to write")
    sh.add_argument("--only", default=None, help="comma-separated template names (default: all)")
    sh.set_defaults(func=_sheet)
    cal = psub.add_parser("calibrate", help="sweep the match threshold on pipeline/prior/calibration/ "
                                            "(paraphrases, unmatched prompts) and test it on the everyday prompts")
    cal.add_argument("--out", help="write the full report (sweep, every everyday prompt) as JSON here")
    cal.add_argument("--threshold", type=float, help="test this threshold instead of the one in use")
    cal.set_defaults(func=_calibrate)


def _list(args: argparse.Namespace) -> int:
    from pipeline.prior.shapes import TEMPLATES

    for t in TEMPLATES.values():
        aliases = f" ({', '.join(t.aliases)})" if t.aliases else ""
        print(f"{t.name}{aliases}: {t.description}")
    return 0


def _sheet(args: argparse.Namespace) -> int:
    from pipeline.common.errors import InputError
    from pipeline.prior.sheet import draw_sheet
    from pipeline.prior.shapes import TEMPLATES

    names = [n.strip() for n in args.only.split(",")] if args.only else list(TEMPLATES)
    unknown = [n for n in names if n not in TEMPLATES]
    if unknown:
        raise InputError("no such template (sculpt prior list)", field="--only", value=unknown)
    print(draw_sheet(names, args.out))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from pipeline.common.errors import InputError
    from pipeline.common.io import write_json
    from pipeline.prior.calibrate import calibrate
    from pipeline.prior.templates import TemplatePrior

    if args.threshold is not None and not 0.0 < args.threshold <= 1.0:
        raise InputError("the threshold is a similarity in (0, 1]", field="--threshold", value=args.threshold)
    prior = TemplatePrior() if args.threshold is None else TemplatePrior(threshold=args.threshold)
    rep = calibrate(prior)
    c, u, e = rep.chosen, rep.at_threshold_in_use, rep.everyday
    print(f"calibration: {rep.n_paraphrases} paraphrases, {rep.n_unmatched} prompts that match none")
    print(f"best F0.5 at threshold {c['threshold']:.2f}: precision {c['precision']:.3f}, recall {c['recall']:.3f}")
    print(f"threshold in use {u['threshold']:.2f}: precision {u['precision']:.3f}, recall {u['recall']:.3f} "
          f"(tp {u['tp']}, fp {u['fp']}, fn {u['fn']}, tn {u['tn']})")
    for w in u["accepted_wrong"]:
        print(f"  accepted wrongly: {w}")
    if rep.exact_in_calibration:
        print(f"  {len(rep.exact_in_calibration)} calibration prompts are exact names (not testing the embedding): "
              + ", ".join(rep.exact_in_calibration))
    print(f"everyday prompts at {u['threshold']:.2f}: {e['accepted_acceptable']}/{e['n']} accepted with an "
          f"acceptable template, {e['refused']} refused, {e['wrong']} silently wrong")
    for row in rep.everyday_rows:
        if row["outcome"] != "accepted":
            print(f"  {row['outcome']}: {row['prompt']!r} (nearest {', '.join(row['nearest'])})")
    if args.out:
        write_json(Path(args.out), rep.to_dict())
        print(f"report written to {args.out}", file=sys.stderr)
    return 0
