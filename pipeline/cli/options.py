"""Options shared by subcommands that run the clay world."""

from __future__ import annotations

import argparse

from pipeline.world.base import DEFAULT_PRESET


def add_world_options(parser: argparse.ArgumentParser, default_preset: str | None = DEFAULT_PRESET,
                      default_seed: int | None = 0) -> None:
    """--preset ci|default|fine and --seed N, wherever the world runs. A None default means "not given":
    the command's config (its dataclass default, --config FILE) decides, and the help names that value."""
    shown = default_preset if default_preset is not None else "from the config"
    parser.add_argument("--preset", default=default_preset,
                        help=f"world preset: ci, default or fine (pipeline/world/presets/*.json; default {shown})")
    parser.add_argument("--seed", type=int, default=default_seed,
                        help=f"seed for every random choice (default {0 if default_seed is None else default_seed})")
