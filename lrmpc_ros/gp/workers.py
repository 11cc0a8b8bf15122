"""Where a refit runs: inline, in a worker thread or in a spawned worker process.

Each is a :class:`concurrent.futures.Executor` with one worker, so the refit scheduler
submits a job and later joins its future without knowing which one it has; the numbers
are the same in all three (the job is a pure function, the adoption step does not
depend on the wall clock).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.process
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor

from .config import REFIT_MODES

__all__ = ["InlineExecutor", "make_executor", "shutdown_executor"]

#: how long a refit worker process may take to exit before it is terminated [s]
WORKER_EXIT_S = 5.0


class InlineExecutor(Executor):
    """Runs the job at submission (refit mode ``'sync'``): a future that is already done."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - reported through the future, as a pool does
            future.set_exception(exc)
        return future


def make_executor(refit_mode: str) -> Executor:
    """The one-worker executor of ``refit_mode`` (``'sync'``, ``'thread'``, ``'process'``).

    A thread pool starts its thread at the first fit; the process worker is spawned and
    started here (about a second, once) so that the first fit does not pay for it.
    """
    if refit_mode == "sync":
        return InlineExecutor()
    if refit_mode == "thread":
        return ThreadPoolExecutor(max_workers=1, thread_name_prefix="gp-refit")
    if refit_mode == "process":
        return _start_process_worker()
    raise ValueError(f"refit_mode must be one of {REFIT_MODES}, got {refit_mode!r}")


def _start_process_worker() -> ProcessPoolExecutor:
    ctx = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init)
    try:
        executor.submit(_warmup).result()  # start the worker now, not mid-run
    except Exception as exc:
        executor.shutdown(wait=False, cancel_futures=True)
        raise RuntimeError(
            "refit_mode='process' could not start its worker process (a script "
            "creating the estimator at import time needs the "
            "`if __name__ == '__main__':` guard); use refit_mode='thread' otherwise"
        ) from exc
    return executor


def shutdown_executor(executor: Executor) -> None:
    """Stop ``executor``; a worker process that has not exited after WORKER_EXIT_S is
    terminated (then killed). Measured: ``ProcessPoolExecutor.shutdown(wait=True)`` of an
    idle one-worker pool can wait forever on Python 3.11 (the worker blocked in its call
    queue, the manager thread joining it), which hung a ROS node's shutdown and a
    spawned reproduce worker at exit."""
    if not isinstance(executor, ProcessPoolExecutor):
        executor.shutdown(wait=True, cancel_futures=True)
        return
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        _stop_process(p)
    manager = getattr(executor, "_executor_manager_thread", None)
    if manager is not None:  # it joins the workers too: let it finish its waitpid
        manager.join(WORKER_EXIT_S)


def _stop_process(p: multiprocessing.process.BaseProcess) -> None:
    """Wait for ``p`` to exit, then terminate it, then kill it; return once it is reaped."""
    for escalate in (None, p.terminate, p.kill):
        if escalate is not None:
            escalate()
        if _wait_reaped(p, WORKER_EXIT_S if escalate is None else 10.0):
            return


def _wait_reaped(p: multiprocessing.process.BaseProcess, timeout: float) -> bool:
    """True once ``p`` has an exit code, within ``timeout`` seconds.

    ``p.join()`` alone is not enough: the pool's manager thread joins the same process,
    and the thread that loses the race for ``waitpid`` gets ECHILD, returns at once and
    sees the process "alive" until the winner has stored the exit code (seen in CI: a
    killed worker still alive after close()).
    """
    deadline = time.monotonic() + timeout
    while True:
        p.join(min(0.05, max(0.0, deadline - time.monotonic())))
        if p.exitcode is not None:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.005)  # join returned early (ECHILD): give the winner the GIL


def _warmup() -> int:
    return 0


def _worker_init() -> None:
    """Refit worker process: single-threaded BLAS (small matrices; a multi-threaded
    BLAS on a shared 2-core machine is up to 20 times slower, results are the same)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: scikit-learn's dependency, not the package's
        return
    threadpool_limits(1)
