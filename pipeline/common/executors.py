"""Executors: map a function over items, in this process, on local processes or on Ray.

Every executor is called as ``EXECUTORS.get(name)(fn, items, workers=..., per_worker=..., address=...)``
and yields ``(item, result)`` as each item finishes, every item exactly once, where result is
``fn(item)``. ``fn`` must be a picklable top-level function (a ``functools.partial`` of one is fine) for
'local' and 'ray'; the items and results must pickle too.

- ``inline``: in this process, one item after another, in the order given. Nothing is pickled and
  nothing starts; use it for small runs, debugging, tests, and where the caller's progress and
  errors should stay in one process (``sculpt train collect``'s default).
- ``local``: a pool of ``workers`` spawned processes on this machine. Items are dealt into chunks of
  at most ``per_worker`` (``worker_chunks``) and each chunk runs in a fresh process, so later items
  reuse its imports and compiled kernels while a bound caps what one process accumulates. With
  several workers each caps its thread pools at its share of the cores (``threads_per_trial``), and
  every worker exits when this process is gone (``exit_with_parent``). Results come back a chunk at
  a time. Use it for many slow items on one machine (``sculpt trials``' default).
- ``ray``: one Ray task per item, each holding 1 CPU (so its thread pools are capped at 1), a Ray
  worker process running up to ``per_worker`` items before it is replaced; on a local Ray (started
  with ``workers`` CPUs, 0 for all of them, and shut down at the end) or on the running cluster at
  ``address``. Needs the ``ray`` extra. Use it for a cluster, or when Ray already runs.

Failures. An exception ``fn`` raises is the caller's: it propagates out of the iteration (inline: as
raised; local: re-raised from the pool; ray: Ray's RayTaskError, also an instance of the original
class). A task whose result never comes back because its process died (killed, out of memory, a
crash) or Ray lost it is yielded as ``(item, TaskFailed(reason))``: 'local' says
``"worker died: <error>"`` for every item of the dead process's chunk and, as the pool is broken then,
of the chunks still running or queued (results already yielded stand; the caller decides, e.g. from
what an item wrote, whether a reported item had in fact finished); 'ray' says
``"ray task failed: <error>"`` for that task.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from .errors import InputError
from .registry import Registry

THREAD_ENVS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
               "LP_NUM_THREADS",  # Mesa llvmpipe, which renders the views
               "CLAYSCULPT_TAICHI_THREADS")


@dataclass(frozen=True)
class TaskFailed:
    """The result of an item whose task never returned (its process died); ``reason`` says why."""

    reason: str


Results = Iterator[tuple[Any, Any]]  # (item, fn(item) or TaskFailed)
EXECUTORS: Registry[Results] = Registry("executor")


# --- worker processes ----------------------------------------------------------------------------
def limit_threads(n: int) -> None:
    """Cap this worker process's thread pools (BLAS/OpenMP, torch, Mesa's llvmpipe, Taichi) at ``n``.

    Each library would otherwise start one thread per core in every worker, so tasks running side
    by side fight over the same cores. Called first thing in a fresh worker, before those load.
    """
    import os
    import sys

    for name in THREAD_ENVS:
        os.environ[name] = str(n)
    if "torch" in sys.modules:  # already started: tell it too (otherwise OMP_NUM_THREADS does)
        sys.modules["torch"].set_num_threads(n)


def threads_per_trial(workers: int) -> int | None:
    """Threads each of ``workers`` concurrent tasks gets: the cores shared out; None for one worker."""
    import os

    workers = max(1, int(workers))
    return None if workers == 1 else max(1, (os.cpu_count() or 1) // workers)


def exit_with_parent(parent_pid: int, poll_s: float = 1.0) -> None:
    """In a worker process: exit as soon as the process that started it (``parent_pid``) is gone, so a
    killed batch leaves no worker running on into folders a restarted batch will use (a trial it was
    writing resumes from its last finished step)."""
    import os
    import threading

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(3)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def worker_chunks(items: list, workers: int, per_worker: int) -> list[list]:
    """Items dealt round-robin into chunks of at most ``per_worker``, and at least ``workers`` chunks
    when there are that many items, so every worker has work."""
    if not items:
        return []
    per = max(1, min(int(per_worker), math.ceil(len(items) / max(1, int(workers)))))
    n = math.ceil(len(items) / per)
    return [items[i::n] for i in range(n)]


def _call(fn: Callable, item: Any, threads: int | None) -> Any:
    """fn(item) in a worker, its thread pools capped at ``threads`` first (None: left alone)."""
    if threads:
        limit_threads(int(threads))
    return fn(item)


def _run_chunk(fn: Callable, items: list, threads: int | None) -> list:
    """[fn(item) for item in items] in one worker process, one after another."""
    return [_call(fn, item, threads) for item in items]


# --- the executors -------------------------------------------------------------------------------
@EXECUTORS.register("inline")
def inline_executor(fn: Callable, items: Sequence, *, workers: int = 1, per_worker: int = 1,
                    address: str | None = None) -> Results:
    """fn(item) for each item in this process, in order (``workers``, ``per_worker``, ``address`` unused)."""
    for item in items:
        yield item, fn(item)


@EXECUTORS.register("local")
def local_executor(fn: Callable, items: Sequence, *, workers: int = 1, per_worker: int = 1,
                   address: str | None = None) -> Results:
    """Items in ``workers`` spawned processes at once, a fresh process for each chunk of up to
    ``per_worker`` items; results come back as chunks finish (``address`` unused).

    (Chunks rather than the pool's own max_tasks_per_child, which can hang when it replaces a worker
    on Python 3.11.)
    """
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    items = list(items)
    if not items:
        return
    ctx = multiprocessing.get_context("spawn")
    threads = threads_per_trial(workers)
    pool = ProcessPoolExecutor(max_workers=max(1, int(workers)), mp_context=ctx, max_tasks_per_child=1,
                               initializer=exit_with_parent, initargs=(os.getpid(),))
    try:
        futures = {pool.submit(_run_chunk, fn, chunk, threads): chunk for chunk in worker_chunks(items, workers,
                                                                                                 per_worker)}
        for fut in as_completed(futures):
            try:
                results = fut.result()
            except BrokenProcessPool as e:  # a worker process died (killed, out of memory)
                for item in futures[fut]:
                    yield item, TaskFailed(f"worker died: {type(e).__name__}: {e}")
                continue
            yield from zip(futures[fut], results)
    finally:  # also when the caller stops early or fn raised: what has not started never does
        pool.shutdown(wait=True, cancel_futures=True)


@EXECUTORS.register("ray")
def ray_executor(fn: Callable, items: Sequence, *, workers: int = 0, per_worker: int = 1,
                 address: str | None = None) -> Results:
    """One Ray task (1 CPU) per item on a local Ray (``address`` None; ``workers`` CPUs, 0 for all) or
    the cluster at ``address``; a Ray worker process runs up to ``per_worker`` items before it is
    replaced. Ray is shut down at the end only if this call started it.

    Whatever the items point at (e.g. output folders) must be on storage every Ray node sees (a local
    Ray always does).
    """
    try:
        import ray
    except ModuleNotFoundError:
        raise InputError("the 'ray' executor needs Ray: pip install 'claysculpt[ray]' (ray==2.60.0)",
                         field="executor", value="ray") from None
    items = list(items)
    if not items:
        return
    started = False
    if not ray.is_initialized():
        kw: dict = {"address": address} if address else {"num_cpus": int(workers) or None}
        ray.init(include_dashboard=False, log_to_driver=False, ignore_reinit_error=True, **kw)
        started = True
    pending: dict = {}
    try:
        remote = ray.remote(num_cpus=1, max_calls=int(per_worker))(_call)
        pending = {remote.remote(fn, item, 1): item for item in items}  # each task holds 1 CPU: 1 thread
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                item = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError:  # fn raised: the caller's
                    raise
                except Exception as e:  # the task's worker died, or Ray lost the task
                    result = TaskFailed(f"ray task failed: {type(e).__name__}: {e}")
                yield item, result
    finally:
        for ref in pending:  # the caller stopped early or fn raised: drop what is left
            try:
                ray.cancel(ref)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass
        if started:
            ray.shutdown()
