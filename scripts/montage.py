"""A labelled grid of trials' final views (the README's pictures): python scripts/montage.py OUT.png DIR... [options]

Each DIR is a trial directory; its ``final/view_<camera>_<px>.png`` is placed in the grid in the order
given, with its shape (trial.json) written under it. ``--before`` adds the view after the last
placement (the coarse sculpture) above each final view.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from PIL import Image, ImageDraw


def _final(trial: Path, camera: str, px: int) -> Image.Image:
    path = trial / "final" / f"view_{camera}_{px}.png"
    if not path.is_file():
        sys.exit(f"montage: {path}: no such view (run the trial to its end first)")
    return Image.open(path).convert("RGB")


def _placed(trial: Path, camera: str) -> Image.Image:
    steps = sorted(p for p in (trial / "steps").iterdir() if p.is_dir())
    last = None
    for s in steps:
        if json.loads((s / "action.json").read_text())["kind"] == "place":
            last = s
    if last is None:
        sys.exit(f"montage: {trial}: no placement step")
    return Image.open(last / f"view_{camera}_224.png").convert("RGB")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python scripts/montage.py")
    p.add_argument("out")
    p.add_argument("trials", nargs="+")
    p.add_argument("--camera", default="iso")
    p.add_argument("--px", type=int, default=512, help="final view size to read (default 512)")
    p.add_argument("--tile", type=int, default=256, help="tile size in the grid (default 256)")
    p.add_argument("--columns", type=int, default=4)
    p.add_argument("--before", action="store_true", help="also the view after the last placement, above")
    args = p.parse_args(argv)
    rows_per = 2 if args.before else 1
    n = len(args.trials)
    cols = min(args.columns, n)
    grid_rows = -(-n // cols)
    label_h = 22
    w, h = cols * args.tile, grid_rows * (rows_per * args.tile + label_h)
    sheet = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for i, t in enumerate(args.trials):
        trial = Path(t)
        meta = json.loads((trial / "trial.json").read_text())
        x, y = (i % cols) * args.tile, (i // cols) * (rows_per * args.tile + label_h)
        if args.before:
            sheet.paste(_placed(trial, args.camera).resize((args.tile, args.tile)), (x, y))
            y += args.tile
        sheet.paste(_final(trial, args.camera, args.px).resize((args.tile, args.tile)), (x, y))
        label = f"{meta.get('shape', meta.get('prompt'))} ({meta.get('source')})"
        draw.text((x + 6, y + args.tile + 4), label, fill=(30, 30, 30))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.out)
    print(f"wrote {args.out} ({n} trials)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
