"""Seeds: every random choice goes through a generator made here from an explicit seed."""

from __future__ import annotations

import hashlib

import numpy as np


def make_rng(seed: int, *streams: str | int) -> np.random.Generator:
    """A numpy Generator for ``seed``, optionally split into an independent named stream.

    ``make_rng(3, "perception")`` and ``make_rng(3, "planner")`` are independent and each
    reproducible, so adding randomness in one part never shifts another part's draws.
    """
    if not streams:
        return np.random.default_rng(int(seed))
    tag = "/".join(str(s) for s in streams).encode()
    extra = int.from_bytes(hashlib.sha256(tag).digest()[:8], "little")
    return np.random.default_rng([int(seed), extra])
