"""The refit worker process behind a pipe (lrmpc_ros/gp/workers.py): results in order,
errors and a dead worker reported through the futures, no thread in the caller's process
(the reason it replaced ProcessPoolExecutor), nothing left behind."""

from __future__ import annotations

import os
import signal
import threading
import time
from concurrent.futures.process import BrokenProcessPool

import pytest

from lrmpc_ros.gp.workers import PipeProcessExecutor, make_executor, shutdown_executor


def _square(x):
    return x * x


def _fail(message):
    raise ValueError(message)


def _slow_square(x, delay):
    time.sleep(delay)
    return x * x


@pytest.fixture
def executor():
    ex = PipeProcessExecutor()
    yield ex
    ex.shutdown()


def test_results_come_back_in_order_and_errors_as_exceptions(executor):
    futures = [executor.submit(_square, k) for k in range(5)]
    failing = executor.submit(_fail, "bad fit")
    last = executor.submit(_square, 7)
    assert last.result(timeout=60) == 49  # reading it reads the earlier replies too
    assert all(f.done() for f in futures) and [f.result() for f in futures] == [0, 1, 4, 9, 16]
    with pytest.raises(ValueError, match="bad fit"):
        failing.result()


def test_no_thread_is_started_in_the_callers_process(executor):
    executor.submit(_square, 2).result(timeout=60)  # the worker is up
    before = {t.ident for t in threading.enumerate()}
    futures = [executor.submit(_slow_square, k, 0.01) for k in range(20)]
    while not futures[-1].done():
        time.sleep(0.001)
    assert [f.result() for f in futures] == [k * k for k in range(20)]
    assert {t.ident for t in threading.enumerate()} == before


def test_done_does_not_wait_and_a_cancelled_job_is_dropped(executor):
    slow = executor.submit(_slow_square, 3, 0.5)
    t0 = time.monotonic()
    assert not slow.done()
    assert time.monotonic() - t0 < 0.1
    assert slow.cancel()  # a discarded fit: its reply is read and dropped
    after = executor.submit(_square, 4)
    assert after.result(timeout=60) == 16
    assert slow.cancelled()


class _Unloadable:
    """Pickles in the worker, cannot be unpickled in the caller (its class is gone there)."""

    def __reduce__(self):
        return (_missing_in_caller, ())


def _missing_in_caller():
    raise RuntimeError("cannot rebuild this reply")


def _unloadable():
    return _Unloadable()


def test_a_reply_that_cannot_be_read_fails_its_future_only(executor):
    bad = executor.submit(_unloadable)
    good = executor.submit(_square, 5)
    assert good.result(timeout=60) == 25
    with pytest.raises(RuntimeError, match="cannot rebuild"):
        bad.result()


def test_result_timeout(executor):
    slow = executor.submit(_slow_square, 3, 0.5)
    with pytest.raises(TimeoutError):
        slow.result(timeout=0.05)
    assert slow.result(timeout=60) == 9


def test_a_dead_worker_fails_the_pending_futures(executor):
    executor.submit(_square, 1).result(timeout=60)
    pending = executor.submit(_slow_square, 2, 30.0)
    os.kill(executor.process.pid, signal.SIGKILL)
    with pytest.raises(BrokenProcessPool):
        pending.result(timeout=60)
    late = executor.submit(_square, 3)
    with pytest.raises(BrokenProcessPool):
        late.result(timeout=60)


def test_shutdown_mid_job_leaves_no_process():
    ex = make_executor("process")
    ex.submit(_slow_square, 2, 30.0)
    t0 = time.monotonic()
    shutdown_executor(ex)
    assert time.monotonic() - t0 < 20.0
    assert ex.process.exitcode is not None and not ex.process.is_alive()
    with pytest.raises(RuntimeError, match="after shutdown"):
        ex.submit(_square, 1)
