"""`sculpt score TRIAL...` and `sculpt plot clip-fits TRIAL... --out DIR` (thin layers over evaluation)."""

from __future__ import annotations

import argparse
import sys

from evaluation.metrics import METRICS

TRAJECTORY_METRICS = METRICS.trajectory_names()


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("score", help="write each trial's scores.json (CLIP, PointCLIP-v2, LLM rating, fits, geometry)",
                       description="Score trial directories. Settings: defaults < --config FILE < flags < --set.")
    p.add_argument("trials", nargs="+", metavar="TRIAL", help="trial directories")
    p.add_argument("--config", help="JSON file of ScoreConfig settings (evaluation.scores.ScoreConfig)")
    p.add_argument("--clip-model", help="CLIP architecture (default ViT-B-32; clay-tiny for a tiny test model)")
    p.add_argument("--clip-pretrained", help="weight tag (default openai), or 'random' (random weights: not real scores)")
    p.add_argument("--clip-checkpoint", metavar="PATH", help="weights file, for machines without the cache")
    p.add_argument("--clip-download", action="store_true", default=None,
                   help="let open_clip download uncached weights (connected machines only)")
    p.add_argument("--device", help="cpu (default), cuda or cuda:N")
    p.add_argument("--batch-size", type=int, help="images per CLIP forward pass (default 32)")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's; 1 is fastest on a shared CPU)")
    p.add_argument("--camera", help="rendered view CLIP scores (default iso)")
    p.add_argument("--image-px", type=int, help="preferred image size in pixels (default 224)")
    p.add_argument("--llm", help="LLM backend for the rating: rule (default), openai, gemini, gguf, or none")
    p.add_argument("--no-pointclip", action="store_true", help="skip PointCLIP-v2 scores")
    p.add_argument("--no-geometry", action="store_true", help="skip shape distances")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any ScoreConfig setting, dotted (e.g. pointclip.projection.views=6); repeatable")
    p.add_argument("--force", action="store_true", help="re-score trials whose scores.json has this config")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_score)

    plot = sub.add_parser("plot", help="plots of scores")
    psub = plot.add_subparsers(dest="plot_kind", metavar="KIND")
    psub.required = True
    f = psub.add_parser("clip-fits", help="score-vs-step scatter with lines of best fit: a panel per shape, "
                                          "a line and colour per source (and per template)",
                        description="Pools every given trial's numbered steps per source, shape and template "
                                    "and fits a least-squares line to each (evaluation.fits); sources are "
                                    "never pooled together.")
    f.add_argument("trials", nargs="+", metavar="TRIAL", help="scored trial directories (or scores.json files)")
    f.add_argument("--out", required=True, help="output folder (PNG, PDF, and a JSON and CSV of the fits)")
    f.add_argument("--metric", default="clip", choices=TRAJECTORY_METRICS,
                   help="a metric scored at every step (evaluation.metrics)")
    f.add_argument("--template", action="append", default=None, help="only this template (repeatable)")
    f.add_argument("--source", action="append", default=None,
                   help="only trials of this source, e.g. pipeline, oracle, human (repeatable)")
    f.set_defaults(func=_plot_fits)


def build_config(args: argparse.Namespace):
    """The ScoreConfig of a `sculpt score` command line (defaults < --config < flags < --set)."""
    from pipeline.common.config import layered

    from .scores import ScoreConfig

    flags = {"clip.model": args.clip_model, "clip.pretrained": args.clip_pretrained,
             "clip.checkpoint": args.clip_checkpoint, "clip.download": args.clip_download,
             "clip.device": args.device, "clip.batch_size": args.batch_size, "clip.threads": args.threads, "camera": args.camera,
             "image_px": args.image_px, "llm.backend": args.llm,
             "pointclip_enabled": False if args.no_pointclip else None,
             "geometry.enabled": False if args.no_geometry else None}
    return layered(ScoreConfig, config_file=args.config, flags=flags, sets=args.set)


def _score(args: argparse.Namespace) -> int:
    from .scores import score_trials

    cfg = build_config(args)
    warn = lambda msg: print(f"sculpt score: {msg}", file=sys.stderr)  # noqa: E731
    results = score_trials(args.trials, cfg, force=args.force, progress=not args.quiet and sys.stderr.isatty(),
                           warn=warn)
    from pipeline.common.io import read_json
    from pipeline.trial import layout

    for root, status in results:
        s = read_json(root / layout.SCORES_JSON)["summary"]
        shown = ", ".join(f"{k}={_fmt(v)}" for k, v in s.items())
        print(f"{status} {root}: {shown}")
    return 0


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _plot_fits(args: argparse.Namespace) -> int:
    from .plots import load_scores, plot_fits

    paths = plot_fits(load_scores(args.trials), args.out, metric=args.metric, templates=args.template,
                      sources=args.source)
    for p in paths:
        print(p)
    return 0
