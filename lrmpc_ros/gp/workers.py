"""Where a refit runs: inline, in a worker thread or in a spawned worker process.

Each is a :class:`concurrent.futures.Executor` with one worker, so the refit scheduler
submits a job and later joins its future without knowing which one it has; the numbers
are the same in all three (the job is a pure function, the adoption step does not
depend on the wall clock).

The worker process is fed through a pipe by :class:`PipeProcessExecutor`, which keeps no
thread in the caller's process. A ``ProcessPoolExecutor`` runs a manager thread and a
queue-feeder thread there; they pickle, unpickle and wake up while the control step runs
and take the GIL from it. Measured on single-dg-harmonic in-process (lrmpc's whole step,
800 steps): with the pool p99 826 us, max 3448 us, 6 steps over 1 ms, every spike at a
fit's submission or result; with the fits inline (no worker at all) p99 464 us, max
567 us. With the pipe, the job is pickled and sent inside the GP's own step, and the
result is read only at its adoption step (docs/realtime.md).
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.process
import time
from collections import deque
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.reduction import ForkingPickler

from .config import REFIT_MODES

__all__ = ["InlineExecutor", "PipeProcessExecutor", "make_executor", "shutdown_executor"]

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


class _PipeFuture(Future):
    """A future of :class:`PipeProcessExecutor`: asking whether it is done reads the
    replies that have arrived; asking for its result waits for its reply."""

    def __init__(self, executor: PipeProcessExecutor):
        super().__init__()
        self._executor = executor

    def done(self) -> bool:
        if not super().done():
            self._executor._collect(self, timeout=0.0)
        return super().done()

    def result(self, timeout=None):
        if not super().done():
            self._executor._collect(self, timeout=timeout)
        return super().result(timeout=0.0 if not super().done() else None)


class PipeProcessExecutor(Executor):
    """One spawned worker process fed through a duplex pipe, no thread in this process
    (module docstring). Jobs run in submission order; ``initializer`` runs once in the
    worker. A worker that dies fails every pending future with ``BrokenProcessPool``."""

    def __init__(self, initializer=None):
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_pipe_worker, args=(child, initializer), name="gp-refit", daemon=True
        )
        self.process.start()
        child.close()
        self._pending: deque[_PipeFuture] = deque()  # futures awaiting a reply, in order
        self._closed = False

    def submit(self, fn, /, *args, **kwargs) -> Future:
        if self._closed:
            raise RuntimeError("cannot submit to a PipeProcessExecutor after shutdown")
        future = _PipeFuture(self)
        try:
            self._conn.send((fn, args, kwargs))
        except (OSError, ValueError) as exc:  # the worker is gone (a broken pipe)
            future.set_exception(BrokenProcessPool(f"the refit worker is gone: {exc}"))
            return future
        self._pending.append(future)
        return future

    def _collect(self, target: Future, timeout: float | None) -> None:
        """Read replies in order until ``target`` has its own or ``timeout`` [s] passes
        (None: wait as long as it takes)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self._pending and not Future.done(target):
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                if not self._conn.poll(wait):
                    return
                message = self._conn.recv_bytes()
            except (EOFError, OSError):
                self._fail_pending(BrokenProcessPool("the refit worker process died"))
                return
            future = self._pending.popleft()
            try:
                ok, value = ForkingPickler.loads(message)
            except Exception as exc:  # noqa: BLE001 - a reply this process cannot unpickle
                ok, value = False, exc
            if future.cancelled():  # a discarded fit: its reply is dropped
                continue
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)

    def _fail_pending(self, exc: BaseException) -> None:
        while self._pending:
            future = self._pending.popleft()
            if not future.cancelled():
                future.set_exception(exc)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop the worker: ask it to exit, then terminate it, then kill it (each after
        ``WORKER_EXIT_S``); pending futures fail. Returns once it is reaped."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(None)
        except (OSError, ValueError):
            pass
        _stop_process(self.process)
        self._conn.close()
        self._fail_pending(BrokenProcessPool("the refit worker was shut down"))


def _pipe_worker(conn, initializer) -> None:
    """The worker process's loop: (fn, args, kwargs) in, (ok, result or exception) out,
    until None or the pipe closes."""
    if initializer is not None:
        initializer()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args, kwargs = job
        try:
            reply = (True, fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - handed to the caller's future
            reply = (False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # noqa: BLE001 - an unpicklable result or exception
            conn.send((False, RuntimeError(f"the refit result could not be sent: {exc!r}")))


def _start_process_worker() -> PipeProcessExecutor:
    executor = PipeProcessExecutor(initializer=_worker_init)
    try:
        executor.submit(_warmup).result(timeout=120.0)  # start the worker now, not mid-run
    except Exception as exc:
        executor.shutdown()
        raise RuntimeError(
            "refit_mode='process' could not start its worker process (a script "
            "creating the estimator at import time needs the "
            "`if __name__ == '__main__':` guard); use refit_mode='thread' otherwise"
        ) from exc
    return executor


def shutdown_executor(executor: Executor) -> None:
    """Stop ``executor`` and wait for it; the process worker's own shutdown terminates
    (then kills) a worker that has not exited after WORKER_EXIT_S."""
    executor.shutdown(wait=True, cancel_futures=True)


def _stop_process(p: multiprocessing.process.BaseProcess) -> None:
    """Wait for ``p`` to exit, then terminate it, then kill it; return once it is reaped
    (this process is the only one joining it: no thread races for its exit code)."""
    for escalate in (None, p.terminate, p.kill):
        if escalate is not None:
            escalate()
        p.join(WORKER_EXIT_S if escalate is None else 10.0)
        if p.exitcode is not None:
            return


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
