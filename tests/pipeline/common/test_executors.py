"""pipeline.common.executors: every executor maps a top-level function over items and gives every result
back once; a process that dies is reported, not lost; inline keeps order; unknown names are refused."""

from __future__ import annotations

import os

import pytest

from pipeline.common.errors import InputError
from pipeline.common.executors import EXECUTORS, TaskFailed, threads_per_trial

DIE = -1  # the item whose process exits at once


def _square(x: int) -> int:
    if x == DIE:
        os._exit(1)  # as if killed: no exception, no result
    return x * x


def _fail(x: int) -> int:
    if x == 2:
        raise ValueError(f"bad item {x}")
    return x


def _omp_threads(_x: int) -> str | None:
    return os.environ.get("OMP_NUM_THREADS")


@pytest.mark.parametrize("name", EXECUTORS.names())
def test_every_executor_returns_every_result_once(name):
    if name == "ray":
        pytest.importorskip("ray", reason="the 'ray' extra is not installed")
    items = list(range(5))
    got = list(EXECUTORS.get(name)(_square, items, workers=2, per_worker=2))
    assert sorted(item for item, _ in got) == items
    assert all(result == item * item for item, result in got)


def test_inline_keeps_order_and_runs_in_this_process():
    seen = []

    def record(x):  # a closure: inline pickles nothing
        seen.append(x)
        return os.getpid()

    got = list(EXECUTORS.get("inline")(record, [3, 1, 2]))
    assert [item for item, _ in got] == seen == [3, 1, 2]
    assert {pid for _, pid in got} == {os.getpid()}


def test_local_reports_a_dead_process_and_keeps_the_others_results():
    got = dict(EXECUTORS.get("local")(_square, [0, 1, 2, DIE], workers=1, per_worker=1))
    assert {k: got[k] for k in (0, 1, 2)} == {0: 0, 1: 1, 2: 4}
    assert isinstance(got[DIE], TaskFailed) and got[DIE].reason.startswith("worker died: BrokenProcessPool")
    # in chunks, the whole chunk of the dead process is reported (its results never came back)
    got = dict(EXECUTORS.get("local")(_square, [0, 1, 2, DIE], workers=1, per_worker=2))  # [[0, 2], [1, DIE]]
    assert got[0] == 0 and got[2] == 4
    assert isinstance(got[1], TaskFailed) and isinstance(got[DIE], TaskFailed)


@pytest.mark.parametrize("name", ["inline", "local"])
def test_an_exception_of_the_function_is_the_callers(name):
    with pytest.raises(ValueError, match="bad item 2"):
        list(EXECUTORS.get(name)(_fail, [0, 1, 2], workers=1, per_worker=3))


def test_local_shares_the_cores_out_between_workers():
    got = dict(EXECUTORS.get("local")(_omp_threads, [0, 1], workers=2, per_worker=1))
    assert set(got.values()) == {str(threads_per_trial(2))}


def test_an_unknown_executor_lists_the_names():
    with pytest.raises(InputError, match="unknown executor 'dask'. Available: inline, local, ray"):
        EXECUTORS.get("dask")
