"""One hyperparameter refit as a pure function of its job: what a refit worker runs.

:func:`run_fit_job` fits the hyperparameters of both axes on a snapshot of the last
``fit_window`` samples (REML for the means ``'constant'``/``'window'``, ML for
``'zero'``; warm start from the hyperparameters in use plus seeded restarts, see
:func:`lrmpc_ros.gp.fit.fit_hyperparameters`) and builds the prediction tables of the
result, so that adopting it is a pointer swap. It depends on the job only (no global
state, no wall clock): inline, in a thread or in a spawned process it gives the same
bits. It never raises; a failure is a result without tables.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError

from .config import GPConfig
from .fit import fit_hyperparameters
from .prediction import AXES
from .tables import PredictionTables, build_tables

__all__ = ["FitJob", "FitResult", "fit_datasets", "run_fit_job"]


@dataclass(frozen=True)
class FitJob:
    """A refit: the settings, q = chi2.ppf(confidence, chi2_dof), the data snapshot
    ``y`` (m, 2) [A] of the last m = fit_window samples (oldest first) with its validity
    ``mask``, the warm start per axis and the fit's index (it seeds the restarts)."""

    cfg: GPConfig
    q: float
    y: np.ndarray
    mask: np.ndarray
    thetas: tuple[np.ndarray, np.ndarray]
    fit_index: int


@dataclass(frozen=True)
class FitResult:
    """Per axis whether a fit was attempted and succeeded; the tables of the fitted
    hyperparameters (None: nothing to adopt); a message on failures."""

    attempted: tuple[bool, bool]
    success: tuple[bool, bool]
    tables: PredictionTables | None
    message: str = ""


def _centre(cfg: GPConfig, y: np.ndarray) -> np.ndarray:
    return y if cfg.mean == "zero" else y - np.mean(y)


def fit_datasets(cfg: GPConfig, y: np.ndarray, mask: np.ndarray) -> list[list | None]:
    """Per axis, the fit data: the snapshot cut into consecutive chunks of ``window``
    samples (the most recent ones), treated as independent realisations (a composite
    likelihood matching the predictor, which only ever sees one window). Complete
    chunks share one kernel matrix (columns of one dataset: one factorisation per
    evaluation whatever their number); chunks with missing samples are separate
    datasets on their valid positions. None: too few valid samples for a fit."""
    m = y.shape[0]
    lc = min(cfg.window, m)
    nc = m // lc
    first = m - nc * lc
    out: list[list | None] = []
    for a in range(AXES):
        cols, parts, count = [], [], 0
        for j in range(nc):
            s = first + j * lc
            sel = mask[s : s + lc, a]
            cnt = int(np.count_nonzero(sel))
            if cnt == lc:
                cols.append(_centre(cfg, y[s : s + lc, a]))
                count += cnt
            elif cnt >= 2:
                idx = np.flatnonzero(sel)
                parts.append((idx, _centre(cfg, y[s + idx, a])[:, None]))
                count += cnt
        ds = [(np.arange(lc), np.column_stack(cols))] if cols else []
        ds += parts
        out.append(ds if ds and count >= cfg.n_min_fit else None)
    return out


def run_fit_job(job: FitJob) -> FitResult:
    """The refit of ``job`` (runs inline, in a thread or a process); never raises."""
    try:
        return _run(job)
    except Exception as exc:  # noqa: BLE001 - a worker never takes the control loop down
        return FitResult((True, True), (False, False), None, f"{type(exc).__name__}: {exc}")


def _run(job: FitJob) -> FitResult:
    cfg = job.cfg
    kernel = cfg.build_kernel()
    data = fit_datasets(cfg, job.y, job.mask)
    fit = _fit_shared if cfg.share_hyperparameters else _fit_per_axis
    thetas, attempted, success, notes = fit(job, kernel, data)
    if not any(success):
        return FitResult(attempted, (False, False), None, "fit failed: " + "; ".join(notes))
    try:
        tables = build_tables(cfg, kernel, thetas, job.q)
    except (LinAlgError, ValueError, FloatingPointError) as exc:
        return FitResult(attempted, (False, False), None, f"tables: {exc}")
    return FitResult(attempted, success, tables, "; ".join(notes))


def _fit(job: FitJob, kernel, datasets, theta0: np.ndarray, seed_axis: int):
    cfg = job.cfg
    return fit_hyperparameters(
        kernel,
        datasets,
        theta0,
        cfg.theta_bounds(),
        n_restarts=cfg.n_restarts,
        seed=[cfg.seed, job.fit_index, seed_axis],
        max_iter=cfg.max_iter,
        restricted=cfg.mean != "zero",  # REML: the constant mean is integrated out
    )


def _fit_per_axis(job: FitJob, kernel, data):
    """One hyperparameter set per axis (seeded by the axis); a failed axis keeps its
    warm start."""
    thetas = [np.array(t, dtype=float) for t in job.thetas]
    attempted, success, notes = [False, False], [False, False], []
    for a in range(AXES):
        if data[a] is None:
            continue
        attempted[a] = True
        out = _fit(job, kernel, data[a], thetas[a], a)
        success[a] = out.success
        if out.success:
            thetas[a] = out.theta
        else:
            notes.append(f"{'dq'[a]}: {out.message}")
    return thetas, tuple(attempted), tuple(success), notes


def _fit_shared(job: FitJob, kernel, data):
    """One set for both axes (joint likelihood of their data; seed axis index 2)."""
    thetas = [np.array(t, dtype=float) for t in job.thetas]
    attempted, success, notes = [False, False], [False, False], []
    datasets = [d for axis_data in data if axis_data is not None for d in axis_data]
    if datasets:
        out = _fit(job, kernel, datasets, thetas[0], 2)
        if not out.success:
            notes.append(f"shared: {out.message}")
        for a in range(AXES):
            attempted[a] = data[a] is not None
            success[a] = out.success and attempted[a]
            if out.success:
                thetas[a] = out.theta.copy()
    return thetas, tuple(attempted), tuple(success), notes
