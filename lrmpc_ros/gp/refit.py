"""Refit scheduling: when a hyperparameter fit starts and when its result is adopted.

A fit starts at the first update ``k`` at which an axis has ``min_fit_samples`` valid
samples, then every ``refit_interval`` steps. It works on a copy of the last
``fit_window`` samples, warm-started from the hyperparameters in use, and its result
is adopted at the first update with time index ``>= k + refit_latency``, joining the
worker there if it is late. The adoption step depends on the time indices only, never
on the wall clock, so the predictions do not depend on the executor (inline, thread
or process, :mod:`lrmpc_ros.gp.workers`) nor on how busy the machine is. A failed or
crashed fit keeps the last good hyperparameters and sets ``fit_failed``.
"""

from __future__ import annotations

import time
from concurrent.futures import Executor, Future
from dataclasses import dataclass

import numpy as np

from .config import GPConfig
from .refit_job import FitJob, FitResult, run_fit_job
from .tables import PredictionTables
from .window import SampleWindow
from .workers import shutdown_executor

__all__ = ["RefitScheduler"]


@dataclass(frozen=True)
class _PendingFit:
    adopt_k: int
    future: Future


class RefitScheduler:
    """Starts fits on ``executor`` and adopts their tables at deterministic steps.

    Parameters
    ----------
    cfg : the estimator's settings (``refit_interval`` 0: never fit).
    q : chi2.ppf(confidence, chi2_dof), for the radii of the adopted tables.
    initial_tables : the tables of the configured initial hyperparameters.
    executor : where fits run (None when fitting is off); shut down by :meth:`close`.

    State read by the estimator: ``tables`` (in use), ``fitted``, ``fit_failed``,
    ``fit_count`` (adopted fits), ``pending``, and ``join_stats`` (wall-clock
    diagnostics of late fits, never used in a computation).
    """

    def __init__(
        self,
        cfg: GPConfig,
        q: float,
        initial_tables: PredictionTables,
        executor: Executor | None,
    ) -> None:
        if cfg.refit_interval > 0 and executor is None:
            raise ValueError("executor is required when refit_interval > 0")
        self._cfg = cfg
        self._q = q
        self._initial_tables = initial_tables
        self._executor = executor
        self.join_stats: dict[str, float] = {"blocked": 0, "max_wait_s": 0.0}
        self.pending: _PendingFit | None = None
        self.reset(keep_hyperparameters=False)

    def reset(self, keep_hyperparameters: bool) -> None:
        """Discard a pending fit; unless asked to keep them, go back to the initial
        hyperparameters. The next fit starts as soon as there are enough samples."""
        if not keep_hyperparameters:
            self.tables = self._initial_tables
            self.fitted = False
            self.fit_failed = False
            self.fit_count = 0
            self._fit_index = 0
        self._discard_pending()
        self._next_fit_k: int | None = None

    def close(self) -> None:
        """Shut the executor down (a pending fit is discarded; no fit starts after)."""
        self._discard_pending()
        if self._executor is not None:
            shutdown_executor(self._executor)
            self._executor = None

    def poll(self, k: int, window: SampleWindow) -> str | None:
        """At update ``k`` (after the sample was pushed): adopt a fit that is due, start
        one that is due, and adopt it at once if ``refit_latency`` is 0. Returns the
        message of a failed or partly failed fit (None: nothing to report)."""
        if self._cfg.refit_interval == 0:
            return None
        first = self._adopt_due(k)
        self._start_due(k, window)
        return self._adopt_due(k) or first

    def _start_due(self, k: int, window: SampleWindow) -> None:
        if self.pending is not None or self._executor is None:
            return
        if self._next_fit_k is not None and k < self._next_fit_k:
            return
        cfg = self._cfg
        values, valid = window.latest(cfg.n_fit)
        if int(np.count_nonzero(valid, axis=0).max()) < cfg.n_min_fit:
            return
        job = FitJob(cfg, self._q, values.copy(), valid.copy(), self.tables.thetas, self._fit_index)
        self._fit_index += 1
        self._next_fit_k = k + cfg.refit_interval
        future = self._executor.submit(run_fit_job, job)
        self.pending = _PendingFit(adopt_k=k + cfg.refit_latency, future=future)

    def _adopt_due(self, k: int) -> str | None:
        pending = self.pending
        if pending is None or k < pending.adopt_k:
            return None
        self.pending = None
        try:
            result = self._join(pending.future)
        except Exception as exc:  # noqa: BLE001 - a dead worker is a failed fit
            self.fit_failed = True
            return f"refit worker: {type(exc).__name__}: {exc}"
        message = f"refit: {result.message}" if result.message else None
        if result.tables is None:
            self.fit_failed = True
            return message
        self.tables = result.tables.make_readonly()
        self.fitted = True
        self.fit_count += 1
        self.fit_failed = any(
            a and not s for a, s in zip(result.attempted, result.success, strict=True)
        )
        return message

    def _join(self, future: Future) -> FitResult:
        if future.done():
            return future.result()
        t0 = time.perf_counter()
        result = future.result()  # the fit is late: the control loop waits for it here
        wait = time.perf_counter() - t0
        self.join_stats["blocked"] += 1
        self.join_stats["max_wait_s"] = max(self.join_stats["max_wait_s"], wait)
        return result

    def _discard_pending(self) -> None:
        if self.pending is not None:
            self.pending.future.cancel()
        self.pending = None
