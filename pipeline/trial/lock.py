"""One writer per trial folder: an exclusive advisory lock on ``<trial>/.lock`` while a trial runs.

Two processes sculpting into one folder (a batch restarted while a worker of the old one still runs,
two users resuming the same trial) would interleave steps and overwrite each other's status. The
lock (fcntl.flock: released by the kernel when its process exits, kill -9 included, so a crashed run
never leaves a stale lock) makes the second one fail at once, naming the folder and the holder.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from pipeline.common.errors import InputError

LOCK_FILE = ".lock"


class TrialBusy(InputError):
    """Another process holds the trial folder's lock (the CLI exits 2 with the one-line reason)."""


@contextlib.contextmanager
def trial_lock(root: str | Path):
    """Hold ``root``/.lock exclusively for the block (creating ``root``); raise TrialBusy, naming the
    holder's pid, when another process holds it."""
    import fcntl

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise TrialBusy(f"another process (pid {holder}) is writing this trial; wait for it or stop it "
                            f"(lock {path})", file=str(root)) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield path
    finally:
        os.close(fd)  # closing the descriptor releases the lock
