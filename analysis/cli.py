"""``sculpt stats alpha|welch|scores-table|table2`` and ``sculpt report``: thin layers over analysis.*.

Heavy libraries (pandas, scipy, matplotlib, krippendorff) are imported inside the handlers, so
``sculpt --help`` stays fast. Results print as JSON on stdout, each with the config that made it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

from pipeline.common.errors import InputError
from pipeline.trial.ratings import QUESTIONS


def _levels(text: str | None) -> list[str] | None:
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise InputError("expected two comma-separated levels, e.g. oracle,pipeline", field="--levels", value=text)
    return parts


def _sources(text: str | None) -> tuple[str, ...] | None:
    if text is None:
        return None
    parts = tuple(p.strip() for p in text.split(","))
    if len(parts) < 2 or not all(parts) or len(set(parts)) != len(parts):
        raise InputError("expected two or more different comma-separated sources, e.g. pipeline,oracle",
                         field="--sources", value=text)
    return parts


def _versions() -> dict:
    from pipeline.common.versions import package_versions

    return package_versions()


def _print_json(obj) -> None:
    from pipeline.common.io import dumps

    sys.stdout.write(dumps(obj, indent=2) + "\n")


# --- handlers ---------------------------------------------------------------------------------------

def cmd_alpha(args) -> int:
    from .agreement import AlphaConfig, alpha_by_question
    from .alpha import DOMAIN
    from .ratings import load_ratings

    cfg = AlphaConfig(level=args.level, bootstrap=args.bootstrap, method=args.method, seed=args.seed,
                      ci=args.ci).check()
    ratings = load_ratings(args.ratings, items=args.items)
    results = alpha_by_question(ratings, cfg, [args.question] if args.question else QUESTIONS)
    if args.question and not results:
        raise InputError(f"no answers to question {args.question!r}", file=args.ratings)
    config = {"ratings": args.ratings, "items": args.items, "question": args.question, "value_domain": list(DOMAIN),
              **asdict(cfg)}
    _print_json({"command": "stats alpha", "config": config, "results": results,
                 "attention_rows_dropped": ratings.attrs.get("attention_rows_dropped", 0), "versions": _versions()})
    return 0


def _read_table(path: str, items: str | None):
    """A ratings table (validated as such) when it has the ratings columns, else any CSV of strings."""
    from .ratings import REQUIRED, load_ratings, read_csv_strings

    df = read_csv_strings(path)
    if all(c in df.columns for c in REQUIRED):
        return load_ratings(path, items=items)
    if items is not None:
        raise InputError("--items applies to a ratings table (rater_id, item_id, question, rating)", file=path)
    return df


def _apply_where(df, path: str, conditions: list[str]):
    from .ratings import where

    for cond in conditions or []:
        if "=" not in cond:
            raise InputError("expected COL=VALUE", field="--where", value=cond)
        col, val = (p.strip() for p in cond.split("=", 1))
        if col not in df.columns:
            raise where(path, "header row", col, f"no such column for --where (found: {', '.join(df.columns)})")
        df = df[df[col].astype(str) == val]
        if df.empty:
            raise where(path, "all rows", col, f"no row has {col} = {val!r}")
    return df


def cmd_welch(args) -> int:
    from .welch import welch_table

    from .ratings import REQUIRED, where

    df = _read_table(args.table, args.items)
    df = _apply_where(df, args.table, args.where)
    if all(c in df.columns for c in REQUIRED) and args.value == "rating" and df["question"].nunique() > 1:
        raise where(args.table, "all rows", "question", f"ratings of questions {', '.join(sorted(set(df['question'])))} "
                    "would be pooled; pick one with --where question=prompt")
    result = welch_table(df, value=args.value, between=args.between, by=args.by, levels=_levels(args.levels),
                         ci=args.ci, path=args.table)
    from .multiple import adjust_welch_family

    adjust_welch_family({args.value: result}, family=f"the per-{args.by} tests of this table" if args.by else "none")
    config = {"table": args.table, "items": args.items, "value": args.value, "between": args.between, "by": args.by,
              "levels": args.levels, "where": args.where or [], "ci": args.ci}
    _print_json({"command": "stats welch", "config": config, "results": result, "versions": _versions()})
    return 0


def cmd_scores_table(args) -> int:
    from datetime import datetime, timezone

    from pipeline.common.io import write_json

    from .scores_table import load_many, summary_rows

    out = Path(args.out)
    if out.suffix != ".csv":
        raise InputError("the output must be a .csv file", field="--out", value=args.out)
    scores = load_many(args.trials)
    df = summary_rows(scores)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    df.to_csv(tmp, index=False)
    tmp.replace(out)
    config_path = out.with_suffix(".config.json")
    write_json(config_path, {"command": "stats scores-table", "trials": args.trials,
                             "files": [s["_file"] for s in scores], "rows": len(df), "versions": _versions(),
                             "created_at": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    print(f"wrote {out} ({len(df)} rows) and {config_path}", file=sys.stderr)
    return 0


def cmd_table2(args) -> int:
    from . import table2
    from .ratings import has_groups, load_ratings
    from .scores_table import load_many, summary_rows

    if not args.ratings and not args.scores:
        raise InputError("give --ratings, --scores or both")
    ratings = load_ratings(args.ratings, items=args.items) if args.ratings else None
    if ratings is not None and not has_groups(ratings):
        raise InputError("the ratings have no shape/source columns; give --items items.csv", file=args.ratings)
    scores = summary_rows(load_many(args.scores)) if args.scores else None
    sources = _sources(args.sources)
    if sources is None:
        found = {str(x) for df in (scores, ratings) if df is not None for x in df["source"]}
        sources = table2.default_sources(found)
    cfg = table2.Table2Config(sources=sources)
    rows = table2.build(scores, ratings, cfg)
    if args.format == "md":
        sys.stdout.write(table2.to_markdown(rows, cfg))
    elif args.format == "tex":
        sys.stdout.write(table2.to_latex(rows, cfg))
    elif args.format == "csv":
        table2.to_csv(rows, sys.stdout, cfg)
    else:
        _print_json({"command": "stats table2", "config": {"ratings": args.ratings, "items": args.items,
                                                           "scores": args.scores, "sources": list(cfg.sources),
                                                           "ddof": cfg.ddof}, "rows": rows})
    return 0


def cmd_report(args) -> int:
    from .synthetic import find_trials, with_synthetic_ratings
    from .report import ReportConfig, make_report

    skipped: list[str] = []
    scores = find_trials(args.scores, skipped) if args.scores else []
    ratings, title, notes = args.ratings, args.title, list(args.note or [])
    if skipped:
        notes.append(f"Left out of --scores, holding no scored trial: {', '.join(skipped)}.")
    if args.synthetic_raters is not None:
        if args.ratings or not scores:
            raise InputError("--synthetic-raters simulates ratings for the --scores trials: give those, "
                             "and no --ratings", field="--synthetic-raters")
        seed = args.seed if args.synthetic_seed is None else args.synthetic_seed
        ratings, title, more = with_synthetic_ratings(scores, args.out, args.synthetic_raters, seed, args.force, title)
        notes += more
    design = args.design
    if design is None and ratings and args.synthetic_raters is None:
        from .design import design_path_for

        found = design_path_for(ratings)
        design = str(found) if found else None  # a survey export's design beside its ratings
    cfg = ReportConfig(out=args.out, ratings=ratings, items=args.items, design=design, scores=scores,
                       title=title, sources=_sources(args.sources), level=args.level, bootstrap=args.bootstrap,
                       bootstrap_method=args.method, seed=args.seed, ci=args.ci, notes=notes,
                       force=args.force, figures=not args.no_figures)
    out = make_report(cfg)
    print(f"report written to {out} (open {out / 'report.html'})", file=sys.stderr)
    return 0


# --- parsers ----------------------------------------------------------------------------------------

def _alpha_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--level", default="ordinal", help="level of measurement: nominal, ordinal (default), interval, ratio")
    p.add_argument("--bootstrap", type=int, default=1000, metavar="N",
                   help="bootstrap resamples for alpha's interval (default 1000; 0 skips it)")
    p.add_argument("--method", default="hayes-krippendorff",
                   help="bootstrap: hayes-krippendorff (default, Hayes & Krippendorff 2007) or units "
                        "(unit-level resampling of items)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")
    p.add_argument("--ci", type=float, default=0.95, help="confidence level (default 0.95)")


def register(sub) -> None:
    """Add ``stats`` (alpha, welch, scores-table, table2) and ``report`` to the sculpt parser."""
    stats = sub.add_parser("stats", help="statistics on ratings tables and scores: alpha, welch, scores-table, table2",
                           description="Statistics on ratings tables and scores.json files; JSON on stdout.")
    ssub = stats.add_subparsers(dest="stats_command", metavar="STATS")
    ssub.required = True

    p = ssub.add_parser("alpha", help="Krippendorff's alpha per question with a bootstrap interval",
                        description="Krippendorff's alpha per question (units = items, value domain 1..5) "
                                    "with a bootstrap interval; JSON on stdout.")
    p.add_argument("ratings", help="ratings CSV: rater_id, item_id, question, rating [, shape, source, ...]")
    p.add_argument("--items", help="items CSV item_id, shape, source (for ratings without those columns)")
    p.add_argument("--question", choices=list(QUESTIONS), help="one question only (default: each present)")
    _alpha_options(p)
    p.set_defaults(func=cmd_alpha)

    p = ssub.add_parser("welch", help="Welch's t-test of a numeric column between two groups",
                        description="Welch's t-test of --value between the two levels of --between, pooled and "
                                    "per level of --by; JSON on stdout.")
    p.add_argument("table", help="CSV: a ratings table or a scores table (sculpt stats scores-table)")
    p.add_argument("--value", required=True, help="numeric column, e.g. rating or clip")
    p.add_argument("--between", required=True, help="two-level group column, e.g. source")
    p.add_argument("--by", help="also test within each level of this column, e.g. shape")
    p.add_argument("--levels", help="the two levels to compare, in order A,B (difference A - B; default: sorted)")
    p.add_argument("--where", action="append", metavar="COL=VALUE",
                   help="keep rows with COL = VALUE first (repeatable), e.g. --where question=prompt")
    p.add_argument("--items", help="items CSV for a ratings table without shape/source")
    p.add_argument("--ci", type=float, default=0.95, help="confidence level of the difference (default 0.95)")
    p.set_defaults(func=cmd_welch)

    p = ssub.add_parser("scores-table", help="flatten scores.json summaries into one CSV row per trial",
                        description="Rows trial, shape, source, seed, clip, pointclip, llm, cd, emd, hd, iou; "
                                    "the config is written next to the CSV as <name>.config.json.")
    p.add_argument("trials", nargs="+", help="trial directories or scores.json files")
    p.add_argument("--out", required=True, help="output CSV")
    p.set_defaults(func=cmd_scores_table)

    p = ssub.add_parser("table2", help="the paper's Table 2 from ratings and scores, on stdout",
                        description="Mean ± population std of CLIP, LLM, H. Prompt, H. Quality per shape and source.")
    p.add_argument("--ratings", help="ratings CSV")
    p.add_argument("--items", help="items CSV item_id, shape, source")
    p.add_argument("--scores", nargs="+", help="trial directories or scores.json files")
    p.add_argument("--sources", help="the sources, in column order (default pipeline,oracle and human when the "
                                     "inputs hold it)")
    p.add_argument("--format", choices=["md", "tex", "csv", "json"], default="md", help="output format (default md)")
    p.set_defaults(func=cmd_table2)

    p = sub.add_parser("report", help="a report folder: Table 2, Welch tests, alpha, figures, Markdown and HTML",
                       description="Write one report folder (report.md, self-contained report.html, tables, "
                                   "tests, figures, config.json); a failure writes nothing.")
    p.add_argument("--ratings", help="ratings CSV (omit for a scores-only report)")
    p.add_argument("--items", help="items CSV item_id, shape, source (for ratings without those columns)")
    p.add_argument("--design", help="the survey's design CSV (rater_id, item_id, status: who was assigned what); "
                                    "default: <ratings>.design.csv when `sculpt survey export` wrote one")
    p.add_argument("--scores", nargs="+", help="trial directories, folders of them, or scores.json files "
                                               "(omit for ratings only)")
    p.add_argument("--synthetic-raters", type=int, metavar="N",
                   help="no survey yet: simulate N raters for the --scores trials (the report is labelled "
                        "SYNTHETIC; their ratings go to <out>-synthetic-ratings.csv)")
    p.add_argument("--synthetic-seed", type=int, metavar="S", help="seed of the simulated raters (default --seed)")
    p.add_argument("--out", required=True, help="report folder to create, e.g. reports/NAME")
    p.add_argument("--title", default="claysculpt evaluation report", help="report title")
    p.add_argument("--sources", help="the sources, in column order; Welch compares the first with each other one "
                                     "(default pipeline,oracle, and human when the inputs hold it)")
    p.add_argument("--note", action="append", help="a line added to the methods section (repeatable)")
    p.add_argument("--force", action="store_true", help="replace an existing report folder")
    p.add_argument("--no-figures", action="store_true", help="skip the figures (tables and tests only)")
    _alpha_options(p)
    p.set_defaults(func=cmd_report)

