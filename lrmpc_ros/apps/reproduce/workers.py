"""The runs of the job list in spawned worker processes (one BLAS thread each), with a
progress bar.

A worker runs one :class:`~lrmpc_ros.apps.reproduce.jobs.Job` through the in-process
loop of ``lrmpc-launch --mode inprocess`` (:func:`run_inprocess`, seed 0; the GP
estimator for lrmpc only, see :mod:`~lrmpc_ros.apps.reproduce.jobs`) and returns a
picklable result: the run's summary.json (:func:`summarize`, unchanged), the dq ripple
per DG, the per-step arrays the figures need (``job.series``) and its wall time. A run
that raises is reported with its error instead of stopping the reproduction.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.reproduce.diagnosis import dq_ripple, passive_thd
from lrmpc_ros.apps.reproduce.jobs import Job, build_scenario, job_settings
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.apps.results.summary import summarize

SEED = 0
#: per-step arrays kept for the figures (those a run has), besides every ``margin.*``
SERIES_KEYS = (
    "t",
    "x_true",
    "r",
    "i_o_meas",
    "gp_mean",
    "gp_radius",
    "p_filt",
    "q_filt",
    "f_hz",
)
#: thread-count variables of the BLAS / OpenMP runtimes, read when a worker starts
_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def series_of(rec: RunRecord) -> dict[str, Any]:
    """The arrays of ``rec`` the figures draw: per DG :data:`SERIES_KEYS` and the tube
    margins, per network bus its voltage magnitude and frequency, and the events."""
    dgs = {
        dg: {k: v for k, v in d.items() if k in SERIES_KEYS or k.startswith("margin.")}
        for dg, d in rec.dgs.items()
    }
    bus = {k: v for k, v in rec.fine.items() if k == "bus.t" or k.endswith((".v_mag", ".f_hz"))}
    return {"dgs": dgs, "bus": bus, "events": list(rec.events)}


def _true_filter(scenario, dg: str) -> tuple[float, float, float]:
    p = scenario.dgs[dg].true_params
    return (p.R_f, p.L_f, p.C_f)


def run_job(job: Job) -> dict[str, Any]:
    """Run ``job`` to the end of its scenario (in the calling process)."""
    t0 = time.perf_counter()
    try:
        scenario = build_scenario(job)
        rec, timing = run_inprocess(
            scenario,
            job.controller,
            SEED,
            job_settings(job, scenario),
            progress=False,
            run_estimator=job.runs_estimator,
        )
        summary = summarize(rec, **timing)
    except Exception as exc:  # noqa: BLE001 - a failed run is a result of the reproduction
        return {"label": job.label, "error": f"{type(exc).__name__}: {exc}", "summary": None}
    return {
        "label": job.label,
        "error": None,
        "summary": summary,
        "ripple": {dg: dq_ripple(rec, dg) for dg in rec.dgs},
        "passive_thd": {dg: passive_thd(rec, dg, _true_filter(scenario, dg)) for dg in rec.dgs},
        "series": series_of(rec) if job.series else None,
        "wall_s": time.perf_counter() - t0,
    }


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """The environment spawned workers inherit: one BLAS / OpenMP thread each (two
    workers on two cores, not two times N threads fighting)."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    os.environ.update(dict.fromkeys(_THREAD_VARIABLES, "1"))
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _progress_bar(enabled: bool):
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("runs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        disable=not enabled,
    )


def run_jobs(jobs: Sequence[Job], workers: int, progress: bool = True) -> dict[Job, dict]:
    """Every job of ``jobs`` in ``workers`` spawned processes; results in the order of
    ``jobs`` (submitted in that order: put the longest first)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if len(set(jobs)) != len(jobs):
        raise ValueError("jobs: the list holds the same run twice (see runs.unique_jobs)")
    done: dict[Job, dict] = {}
    with (
        one_blas_thread(),
        ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool,
        _progress_bar(progress) as bar,
    ):
        task = bar.add_task("runs", total=len(jobs), last="")
        futures = {pool.submit(run_job, job): job for job in jobs}
        for fut in as_completed(futures):
            job = futures[fut]
            done[job] = fut.result()
            bar.update(task, advance=1, last=job.label)
    return {job: done[job] for job in jobs}
