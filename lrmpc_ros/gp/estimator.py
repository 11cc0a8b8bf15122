"""GP load-current estimator: sliding window, fast path, deterministic background refit.

The estimator predicts the measured load current ``w_1 = i_o = [i_od, i_oq]`` [A] for
the offsets ``1..H`` after the last sample, one independent GP per axis with the time
index as input (paper section "Load's current prediction using Gaussian Process" and
eq. (distsethat)). Typical use in the control loop::

    est = GPLoadEstimator(GPConfig(window=48, horizon=6))
    pred = est.step(k, i_o)          # = est.update(k, i_o); est.predict()
    w_hat_half_width = pred.half_width   # (H, 2): radius + dmu

Fast path: with a stationary kernel and uniform sampling the kernel matrix of a full
window is the same at every step until the hyperparameters change, so the weights
``W[a, h-1] = (K + sigma_n^2 I)^-1 k_h`` (with the mean handling folded in) and the
data-independent predictive variances are computed once per fit; a step is then a
write into a ring buffer and one small matrix-vector product per axis. A window with
a few missing samples (up to max(4, n/8)) downdates these tables exactly (missing
values replaced by their conditional mean, see ``fit.gp_precision``); a window that
is not full (start-up) or misses more uses the exact GP on the valid samples (one
small Cholesky per axis and step).

Determinism: a fit started at update ``k`` works on a copy of the data up to ``k``, is
seeded by ``(seed, fit index, axis)`` and is adopted at the first update with time
index ``>= k + refit_latency`` (joining the worker there if needed), whatever the
refit mode and the wall-clock timing: thread, process and sync modes give bit-for-bit
the same predictions.
"""

from __future__ import annotations

import math
import multiprocessing
import operator
import time
from collections.abc import Mapping
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.linalg import LinAlgError
from scipy.stats import chi2

from .config import GPConfig
from .fit import fit_hyperparameters, gp_precision, gp_weights

__all__ = ["GPHyperparameters", "GPLoadEstimator", "GPPrediction"]

_AXES = 2


@dataclass(frozen=True)
class GPHyperparameters:
    """Hyperparameters of one axis: ``names`` (kernel parameters, then ``sigma_n``)."""

    kernel: str
    names: tuple[str, ...]
    values: tuple[float, ...]

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]


@dataclass(frozen=True, slots=True)
class GPPrediction:
    """Prediction for the offsets ``1..H`` after the last sample (row ``h-1`` is ``k+h``).

    Arrays are read-only; axis 1 (or the only axis) is ``(d, q)``.

    k : time index of the last sample given to ``update`` (None before any).
    mean : (H, 2) predictive mean mu* [A].
    var : (H, 2) predictive variance sigma*^2 [A^2] (of a new measurement if
        ``noisy_prediction``, else of the latent current).
    radius : (H, 2) confidence half-width sqrt(chi2.ppf(confidence, chi2_dof) * var) [A]:
        with 2 dof the half-widths of the box bounding the ellipse of eq. (distsethat).
    dmu : (2,) the paper's Delta mu per axis [A]: max |mu*(t+1) - mu*(t)| of the
        one-step-ahead mean over the last ``dmu_window`` steps.
    dmu_revision : (2,) max over the last ``dmu_window`` steps and over h = 1..H-1 of
        |mu*(k+h | k) - mu*(k+h | k-1)|, how much the prediction of the same instant
        changes from one step to the next [A] (0 for H = 1): the relevant Delta mu
        when the controller uses the per-offset means (see docs/gp.md).
    resid : (2,) max |i_o(t) - mu*(t)| of the one-step-ahead prediction over the last
        ``dmu_window`` steps [A] (empirical check of the band, not part of W-hat).
    innovation : (2,) |i_o(k) - mu*(k)| / sigma*(k) of this update's sample against the
        previous one-step prediction (dimensionless; 0 if there is none or the sample
        is bad). Values >> 3 mean the band was wrong: a switching event, a load step;
        the window then needs ``window`` steps to forget the old regime.
    valid : both axes have >= ``min_valid_samples`` valid samples in the window, the
        mean is not held/prior, and the hyperparameters are fitted (or fitting is off,
        ``refit_interval=0``, so the configured ones are final).
    stale : an axis had no valid sample in the window: its mean is the last valid
        value (or ``prior_mean``) and its variance the prior one.
    fitted : the hyperparameters come from a fit (False: the configured initial ones).
    fit_failed : the last fit failed for some axis (its last good values are kept).
    bad_sample : the sample of this update was rejected (non-finite, out of range,
        wrong shape, or a time index not after the previous one).
    fast_path : the precomputed weights were used for both axes.
    n_samples : (d, q) valid samples in the window.
    fit_count : number of fits adopted so far (changes when var/radius change).
    hyperparameters : (d, q) :class:`GPHyperparameters` in use.
    """

    k: int | None
    mean: np.ndarray
    var: np.ndarray
    radius: np.ndarray
    dmu: np.ndarray
    dmu_revision: np.ndarray
    resid: np.ndarray
    innovation: np.ndarray
    valid: bool
    stale: bool
    fitted: bool
    fit_failed: bool
    bad_sample: bool
    fast_path: bool
    n_samples: tuple[int, int]
    fit_count: int
    hyperparameters: tuple[GPHyperparameters, GPHyperparameters]

    @property
    def horizon(self) -> int:
        return self.mean.shape[0]

    @property
    def offsets(self) -> np.ndarray:
        """Offsets 1..H of the rows."""
        return np.arange(1, self.mean.shape[0] + 1)

    @property
    def half_width(self) -> np.ndarray:
        """(H, 2) half-widths of the box W-hat for w_1: radius + dmu [A]."""
        return self.radius + self.dmu[None, :]


def _parse_k(k: Any) -> int | None:
    """The integer time index, or None (bool, non-integral, non-finite, not a number)."""
    if isinstance(k, (bool, np.bool_)):
        return None
    try:
        return operator.index(k)
    except TypeError:
        pass
    try:
        kf = float(k)
    except (TypeError, ValueError):
        return None
    return int(kf) if math.isfinite(kf) and kf.is_integer() else None


def _parse_sample(i_o: Any) -> np.ndarray:
    """(2,) float array of the sample; NaNs if it is not two numbers."""
    try:
        a, b = i_o
        return np.array((float(a), float(b)))
    except (TypeError, ValueError, OverflowError):
        pass
    try:
        x = np.asarray(i_o, dtype=float).reshape(-1)
        if x.shape[0] == _AXES:
            return x
    except (TypeError, ValueError, OverflowError):
        pass
    return np.full(_AXES, np.nan)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


_ZERO2 = _readonly(np.zeros(_AXES))


@dataclass(frozen=True)
class _Tables:
    """Fast-path tables for one hyperparameter set per axis."""

    thetas: tuple[np.ndarray, np.ndarray]
    W: np.ndarray  # (2, H, n)
    var: np.ndarray  # (H, 2)
    radius: np.ndarray  # (H, 2)
    prior_var: np.ndarray  # (2,)
    hyper: tuple[GPHyperparameters, GPHyperparameters]
    P: np.ndarray | None = None  # (2, n, n) for the missing-sample downdate (not 'window')


def _build_tables(cfg: GPConfig, kernel, thetas, q: float) -> _Tables:
    n, H = cfg.window, cfg.horizon
    t_train = np.arange(-n + 1, 1)
    t_test = np.arange(1, H + 1)
    W = np.empty((_AXES, H, n))
    var = np.empty((H, _AXES))
    prior_var = np.empty(_AXES)
    P = None if cfg.mean == "window" else np.empty((_AXES, n, n))
    names = kernel.param_names + ("sigma_n",)
    hyper = []
    for a in range(_AXES):
        th = np.asarray(thetas[a], dtype=float)
        Wa, va = gp_weights(
            kernel, th[:-1], float(th[-1]), t_train, t_test, cfg.mean, cfg.noisy_prediction
        )
        if not (np.isfinite(Wa).all() and np.isfinite(va).all()):
            raise LinAlgError("non-finite predictive weights")
        W[a], var[:, a] = Wa, va
        if P is not None:
            P[a] = gp_precision(kernel, th[:-1], float(th[-1]), t_train, cfg.mean)
            if not np.isfinite(P[a]).all():
                raise LinAlgError("non-finite precision matrix")
        prior_var[a] = float(kernel(np.zeros(1), th[:-1])[0]) + float(th[-1]) ** 2
        hyper.append(GPHyperparameters(kernel.name, names, tuple(float(x) for x in th)))
    radius = np.sqrt(q * var)
    thetas = tuple(_readonly(np.array(t, dtype=float)) for t in thetas)
    return _Tables(
        thetas,
        _readonly(W),
        _readonly(var),
        _readonly(radius),
        _readonly(prior_var),
        tuple(hyper),
        None if P is None else _readonly(P),
    )


@dataclass(frozen=True)
class _FitJob:
    cfg: GPConfig
    q: float
    y: np.ndarray  # (m, 2) the last m = fit_window samples, oldest first
    mask: np.ndarray  # (m, 2) valid samples
    thetas: tuple[np.ndarray, np.ndarray]  # warm start per axis
    fit_index: int


@dataclass(frozen=True)
class _FitResult:
    thetas: tuple[np.ndarray, np.ndarray]
    attempted: tuple[bool, bool]
    success: tuple[bool, bool]
    nlml: tuple[float, float]
    tables: _Tables | None
    message: str = ""


def _centre(cfg: GPConfig, y: np.ndarray) -> np.ndarray:
    return y if cfg.mean == "zero" else y - np.mean(y)


def _fit_datasets(cfg: GPConfig, y: np.ndarray, mask: np.ndarray) -> list[list | None]:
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
    for a in range(_AXES):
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


def run_fit_job(job: _FitJob) -> _FitResult:
    """The refit: a pure function of the job (runs inline, in a thread or a process)."""
    cfg = job.cfg
    try:
        kernel = cfg.build_kernel()
        bounds = cfg.theta_bounds()
        restricted = cfg.mean != "zero"  # REML: the constant mean is integrated out
        thetas = [np.array(t, dtype=float) for t in job.thetas]
        attempted = [False, False]
        success = [False, False]
        nlml = [math.nan, math.nan]
        notes: list[str] = []
        data = _fit_datasets(cfg, job.y, job.mask)
        if cfg.share_hyperparameters:
            ds = [d for axis_ds in data if axis_ds is not None for d in axis_ds]
            if ds:
                out = fit_hyperparameters(
                    kernel,
                    ds,
                    thetas[0],
                    bounds,
                    n_restarts=cfg.n_restarts,
                    seed=[cfg.seed, job.fit_index, 2],
                    max_iter=cfg.max_iter,
                    restricted=restricted,
                )
                if not out.success:
                    notes.append(f"shared: {out.message}")
                for a in range(_AXES):
                    attempted[a] = data[a] is not None
                    success[a] = out.success and attempted[a]
                    nlml[a] = out.nlml
                    if out.success:
                        thetas[a] = out.theta.copy()
        else:
            for a in range(_AXES):
                if data[a] is None:
                    continue
                attempted[a] = True
                out = fit_hyperparameters(
                    kernel,
                    data[a],
                    thetas[a],
                    bounds,
                    n_restarts=cfg.n_restarts,
                    seed=[cfg.seed, job.fit_index, a],
                    max_iter=cfg.max_iter,
                    restricted=restricted,
                )
                success[a], nlml[a] = out.success, out.nlml
                if out.success:
                    thetas[a] = out.theta
                else:
                    notes.append(f"{'dq'[a]}: {out.message}")
        if not any(success):
            return _FitResult(
                tuple(job.thetas),
                tuple(attempted),
                (False, False),
                tuple(nlml),
                None,
                "fit failed: " + "; ".join(notes),
            )
        try:
            tables = _build_tables(cfg, kernel, thetas, job.q)
        except (LinAlgError, ValueError, FloatingPointError) as exc:
            return _FitResult(
                tuple(job.thetas),
                tuple(attempted),
                (False, False),
                tuple(nlml),
                None,
                f"tables: {exc}",
            )
        return _FitResult(
            tuple(thetas), tuple(attempted), tuple(success), tuple(nlml), tables, "; ".join(notes)
        )
    except Exception as exc:  # noqa: BLE001 - a worker never takes the control loop down
        return _FitResult(
            tuple(job.thetas),
            (True, True),
            (False, False),
            (math.nan, math.nan),
            None,
            f"{type(exc).__name__}: {exc}",
        )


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


@dataclass
class _Pending:
    adopt_k: int
    future: Future | None = None
    result: _FitResult | None = None
    started_k: int = 0


class GPLoadEstimator:
    """Sliding-window GP predictor of the dq load current (ROS-free, one per DG).

    Parameters
    ----------
    config : :class:`GPConfig` or a mapping for :meth:`GPConfig.from_dict`
        (None: defaults).

    Methods
    -------
    update(k, i_o) : ingest the sample ``i_o = (i_od, i_oq)`` [A] taken at integer
        time index ``k`` and compute the prediction; returns True if the sample was
        accepted. Never raises.
    predict() : the :class:`GPPrediction` for offsets 1..H after the last sample.
    step(k, i_o) : ``update`` then ``predict``.
    close() : stop the refit worker (also via ``with GPLoadEstimator(...) as est``).
    """

    def __init__(self, config: GPConfig | Mapping[str, Any] | None = None) -> None:
        if config is None:
            cfg = GPConfig()
        elif isinstance(config, GPConfig):
            cfg = config
        elif isinstance(config, Mapping):
            cfg = GPConfig.from_dict(config)
        else:
            raise ValueError(f"config must be a GPConfig or a mapping, got {type(config).__name__}")
        self.config = cfg
        self._kernel = cfg.build_kernel()
        self._q = float(chi2.ppf(cfg.confidence, cfg.chi2_dof))
        self._n = cfg.window
        self._H = cfg.horizon
        self._nh = max(cfg.window, cfg.n_fit)
        self._offsets = np.arange(1, self._H + 1)
        self._shift = cfg.mean != "zero"
        # up to this many missing samples in the window: downdate the precomputed
        # predictor (exact, O(n m + m^3)); more (start-up): the exact GP on the valid ones
        self._max_downdate = max(4, cfg.window // 8)
        self._prior_mean = np.array(cfg.prior_mean, dtype=float)
        theta0 = cfg.theta0()
        self._initial_tables = _build_tables(cfg, self._kernel, (theta0, theta0), self._q)
        self._executor: Executor | None = None
        if cfg.refit_mode == "process" and cfg.refit_interval > 0:
            ctx = multiprocessing.get_context("spawn")
            self._executor = ProcessPoolExecutor(
                max_workers=1, mp_context=ctx, initializer=_worker_init
            )
            try:
                self._executor.submit(_warmup).result()  # start the worker now, not mid-run
            except Exception as exc:
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = None
                raise RuntimeError(
                    "refit_mode='process' could not start its worker process (a script "
                    "creating the estimator at import time needs the "
                    "`if __name__ == '__main__':` guard); use refit_mode='thread' otherwise"
                ) from exc
        self.last_error: str | None = None
        # diagnostics only (wall clock, never used in a computation)
        self.join_stats: dict[str, float] = {"blocked": 0, "max_wait_s": 0.0}
        self.reset()

    # --- lifecycle ----------------------------------------------------------------------
    def reset(self, keep_hyperparameters: bool = False) -> None:
        """Forget all samples (and, unless asked to keep them, the fitted hyperparameters)."""
        nh = self._nh
        self._y2 = np.zeros((2 * nh, _AXES))
        self._m2 = np.zeros((2 * nh, _AXES), dtype=bool)
        self._p = nh - 1
        self._k_last: int | None = None
        self._last_missing = [0, 0]
        self._reset_k: list[int | None] = [None, None]
        self._last_valid = self._prior_mean.copy()
        self._have_valid = [False, False]
        if not keep_hyperparameters or not hasattr(self, "_tables"):
            self._tables = self._initial_tables
            self._fitted = False
            self._fit_failed = False
            self._fit_count = 0
            self._fit_index = 0
        self._discard_pending()
        self._next_fit_k: int | None = None
        nd = self.config.n_dmu
        # one ring for the three running maxima: columns dmu (0:2), revision (2:4), resid (4:6)
        self._ring = np.zeros((nd, 3 * _AXES))
        self._ring_i = 0
        self._mu1_prev: np.ndarray | None = None
        self._var1_prev: np.ndarray | None = None
        self._mean_prev: np.ndarray | None = None
        self._innovation = _ZERO2
        self._pred = self._prior_prediction(bad=False)

    def close(self) -> None:
        """Shut the refit worker down (a pending fit is discarded)."""
        self._discard_pending()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def __enter__(self) -> GPLoadEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _discard_pending(self) -> None:
        pending = getattr(self, "_pending", None)
        if pending is not None and pending.future is not None:
            pending.future.cancel()
        self._pending: _Pending | None = None

    # --- public state -------------------------------------------------------------------
    @property
    def k_last(self) -> int | None:
        return self._k_last

    @property
    def hyperparameters(self) -> tuple[GPHyperparameters, GPHyperparameters]:
        return self._tables.hyper

    @property
    def fit_count(self) -> int:
        return self._fit_count

    @property
    def fit_pending(self) -> bool:
        return self._pending is not None

    def window_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the prediction window: time indices (n,), values (n, 2), valid mask."""
        n, nh = self._n, self._nh
        s, e = self._p + nh - n + 1, self._p + nh + 1
        k = 0 if self._k_last is None else self._k_last
        return np.arange(k - n + 1, k + 1), self._y2[s:e].copy(), self._m2[s:e].copy()

    # --- control-loop interface ---------------------------------------------------------
    def step(self, k: int, i_o: Any) -> GPPrediction:
        """Ingest the sample at ``k`` and return the prediction for ``k+1..k+H``."""
        self.update(k, i_o)
        return self._pred

    def predict(self) -> GPPrediction:
        """The prediction for offsets 1..H after the last sample (computed by update)."""
        return self._pred

    def update(self, k: int, i_o: Any) -> bool:
        """Ingest one sample; returns True if it was accepted. Never raises."""
        try:
            return self._update(k, i_o)
        except Exception as exc:  # noqa: BLE001 - last resort, the control loop must go on
            self.last_error = f"{type(exc).__name__}: {exc}"
            self._pred = self._fallback_prediction()
            return False

    # --- internals ----------------------------------------------------------------------
    def _push(self, row: np.ndarray, mask: np.ndarray) -> None:
        p = self._p + 1
        if p == self._nh:
            p = 0
        self._p = p
        self._y2[p] = row
        self._y2[p + self._nh] = row
        self._m2[p] = mask
        self._m2[p + self._nh] = mask

    def _update(self, k: Any, i_o: Any) -> bool:
        kk = _parse_k(k)
        if kk is None or (self._k_last is not None and kk <= self._k_last):
            self._pred = replace(self._pred, bad_sample=True)
            return False
        x = _parse_sample(i_o)
        lim = self.config.max_abs
        bad = np.array([not (abs(x[0]) <= lim), not (abs(x[1]) <= lim)])  # NaN -> bad
        # time bookkeeping: a gap is missing data
        if self._k_last is None:
            self._last_missing = [kk - 1, kk - 1]
        elif kk > self._k_last + 1:
            gap = min(kk - self._k_last - 1, self._nh)
            nanrow = np.full(_AXES, np.nan)
            nomask = np.zeros(_AXES, dtype=bool)
            for _ in range(gap):
                self._push(nanrow, nomask)
            self._last_missing = [kk - 1, kk - 1]
            self._mu1_prev = None
            self._mean_prev = None
        mask = np.ones(_AXES, dtype=bool)
        any_bad = bool(bad.any())
        if any_bad:
            x = x.copy()
            for a in range(_AXES):
                if not bad[a]:
                    continue
                if self.config.bad_sample_policy == "hold" and self._have_valid[a]:
                    x[a] = self._last_valid[a]
                else:
                    x[a] = np.nan
                    mask[a] = False
                    self._last_missing[a] = kk
        # one-step residual of the previous prediction (made at k-1 for k)
        prev_k = self._k_last
        ri = self._ring_i
        if prev_k is not None and kk == prev_k + 1 and self._mu1_prev is not None:
            r = np.abs(x - self._mu1_prev)
            r[~mask | bad] = 0.0
            self._ring[ri, 4:6] = r
            self._innovation = _readonly(r / np.sqrt(np.maximum(self._var1_prev, 1e-300)))
        else:
            self._ring[ri, 4:6] = 0.0
            self._innovation = _ZERO2
        cp = self.config.changepoint_sigma
        if cp is not None:  # a sample far outside the band starts a new window
            for a in range(_AXES):
                if self._innovation[a] > cp:
                    self._reset_k[a] = kk
                    self._last_missing[a] = max(self._last_missing[a], kk - 1)
        self._push(x, mask)
        for a in range(_AXES):
            if mask[a] and not bad[a]:
                self._last_valid[a] = x[a]
                self._have_valid[a] = True
        self._k_last = kk
        # refit schedule: adopt due result, start due fit, adopt (latency 0)
        if self.config.refit_interval > 0:
            self._maybe_adopt(kk)
            self._maybe_start(kk)
            self._maybe_adopt(kk)
        self._pred = self._compute(kk, any_bad)
        return not any_bad

    def _maybe_start(self, k: int) -> None:
        if self._pending is not None:
            return
        if self._next_fit_k is not None and k < self._next_fit_k:
            return
        cfg = self.config
        m, nh = cfg.n_fit, self._nh
        s, e = self._p + nh - m + 1, self._p + nh + 1
        counts = np.count_nonzero(self._m2[s:e], axis=0)
        if int(counts.max()) < cfg.n_min_fit:
            return
        job = _FitJob(
            cfg,
            self._q,
            self._y2[s:e].copy(),
            self._m2[s:e].copy(),
            self._tables.thetas,
            self._fit_index,
        )
        self._fit_index += 1
        self._next_fit_k = k + cfg.refit_interval
        pending = _Pending(adopt_k=k + cfg.refit_latency, started_k=k)
        if cfg.refit_mode == "sync":
            pending.result = run_fit_job(job)
        else:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gp-refit")
            pending.future = self._executor.submit(run_fit_job, job)
        self._pending = pending

    def _maybe_adopt(self, k: int) -> None:
        pending = self._pending
        if pending is None or k < pending.adopt_k:
            return
        self._pending = None
        res = pending.result
        if res is None:
            try:
                if not pending.future.done():
                    t0 = time.perf_counter()
                    res = pending.future.result()  # join: the fit is late
                    wait = time.perf_counter() - t0
                    self.join_stats["blocked"] += 1
                    self.join_stats["max_wait_s"] = max(self.join_stats["max_wait_s"], wait)
                else:
                    res = pending.future.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker is a failed fit
                self.last_error = f"refit worker: {type(exc).__name__}: {exc}"
                res = None
        if res is None or res.tables is None:
            self._fit_failed = True
            if res is not None and res.message:
                self.last_error = f"refit: {res.message}"
            return
        if res.message:
            self.last_error = f"refit: {res.message}"
        for arr in (
            res.tables.W,
            res.tables.var,
            res.tables.radius,
            res.tables.prior_var,
            res.tables.P,
        ):
            if arr is not None:
                arr.flags.writeable = False  # (arrays unpickled from a worker process)
        self._tables = res.tables
        self._fitted = True
        self._fit_count += 1
        self._fit_failed = any(a and not s for a, s in zip(res.attempted, res.success, strict=True))

    def _compute(self, k: int, bad: bool) -> GPPrediction:
        n, nh, tb = self._n, self._nh, self._tables
        s, e = self._p + nh - n + 1, self._p + nh + 1
        Y = self._y2[s:e]
        full0 = k - self._last_missing[0] >= n
        full1 = k - self._last_missing[1] >= n
        stale = False
        if full0 and full1:
            if self._shift:
                ref = Y[-1]
                d = Y - ref
                mean = ref + np.matmul(tb.W, d.T[:, :, None])[:, :, 0].T
            else:
                mean = np.matmul(tb.W, Y.T[:, :, None])[:, :, 0].T
            var, radius = tb.var, tb.radius
            n_samples = (n, n)
            fast = True
        else:
            fast = False
            M = self._m2[s:e]
            for a in range(_AXES):  # samples before a change point are not used
                rk = self._reset_k[a]
                if rk is not None and rk > k - n + 1:
                    if M.base is not None:
                        M = M.copy()
                    M[: rk - (k - n + 1), a] = False
            mean = np.empty((self._H, _AXES))
            var = np.empty((self._H, _AXES))
            ns = []
            for a, full in ((0, full0), (1, full1)):
                if full:
                    ya = Y[:, a]
                    ref = ya[-1] if self._shift else 0.0
                    mean[:, a] = ref + tb.W[a] @ (ya - ref)
                    var[:, a] = tb.var[:, a]
                    ns.append(n)
                    continue
                idx = np.flatnonzero(M[:, a])
                ns.append(int(idx.shape[0]))
                ok = False
                n_miss = n - idx.shape[0]
                if tb.P is not None and 0 < n_miss <= self._max_downdate:
                    ok = self._downdate(a, idx, Y[:, a], M[:, a], mean, var)
                if not ok and idx.shape[0] > 0:
                    th = tb.thetas[a]
                    try:
                        Wa, va = gp_weights(
                            self._kernel,
                            th[:-1],
                            float(th[-1]),
                            idx - (n - 1),
                            self._offsets,
                            self.config.mean,
                            self.config.noisy_prediction,
                        )
                        ya = Y[idx, a]
                        ref = ya[-1] if self._shift else 0.0
                        mean[:, a] = ref + Wa @ (ya - ref)
                        var[:, a] = va
                        ok = bool(np.isfinite(mean[:, a]).all() and np.isfinite(va).all())
                    except (LinAlgError, ValueError, FloatingPointError):
                        ok = False
                if not ok:
                    stale = True
                    mean[:, a] = self._last_valid[a]
                    var[:, a] = tb.prior_var[a]
            n_samples = (ns[0], ns[1])
            radius = _readonly(np.sqrt(self._q * var))
            _readonly(var)
        if not np.isfinite(mean).all():  # overflow guard: never NaN out
            mean = np.where(np.isfinite(mean), mean, self._last_valid[None, :])
            stale = True
        _readonly(mean)
        ri = self._ring_i
        prev = self._mean_prev
        ring = self._ring
        if prev is not None:
            ring[ri, 0:2] = np.abs(mean[0] - prev[0])
            if self._H > 1:
                ring[ri, 2:4] = np.abs(mean[:-1] - prev[1:]).max(axis=0)
        else:
            ring[ri, 0:4] = 0.0
        self._mean_prev = mean
        self._mu1_prev = mean[0]
        self._var1_prev = var[0]
        self._ring_i = ri + 1 if ri + 1 < ring.shape[0] else 0
        mx = ring.max(axis=0)
        dmu, rev, resid = _readonly(mx[0:2]), _readonly(mx[2:4]), _readonly(mx[4:6])
        nmin = self.config.n_min_valid
        valid = (
            (not stale)
            and n_samples[0] >= nmin
            and n_samples[1] >= nmin
            and (self._fitted or self.config.refit_interval == 0)
        )
        return GPPrediction(
            k,
            mean,
            var,
            radius,
            dmu,
            rev,
            resid,
            self._innovation,
            valid,
            stale,
            self._fitted,
            self._fit_failed,
            bad,
            fast,
            n_samples,
            self._fit_count,
            tb.hyper,
        )

    def _downdate(
        self,
        a: int,
        idx: np.ndarray,
        ya: np.ndarray,
        ma: np.ndarray,
        mean: np.ndarray,
        var: np.ndarray,
    ) -> bool:
        """Axis ``a`` with a few missing samples from the precomputed tables (exact)."""
        tb = self._tables
        J = np.flatnonzero(~ma)
        P, W = tb.P[a], tb.W[a]
        ref = ya[idx[-1]] if self._shift else 0.0
        d = ya - ref
        d[J] = 0.0
        PJJ = P[np.ix_(J, J)]
        rhs = P[J] @ d
        WJ = W[:, J]
        try:
            if J.shape[0] == 1:
                pjj = PJJ[0, 0]
                if not pjj > 0.0:
                    return False
                d[J] = -rhs / pjj
                dv = WJ[:, 0] * WJ[:, 0] / pjj
            else:
                sol = np.linalg.solve(PJJ, np.column_stack([rhs, WJ.T]))
                d[J] = -sol[:, 0]
                dv = np.einsum("hm,mh->h", WJ, sol[:, 1:])
        except np.linalg.LinAlgError:
            return False
        mu = ref + W @ d
        va = tb.var[:, a] + np.maximum(dv, 0.0)
        if not (np.isfinite(mu).all() and np.isfinite(va).all()):
            return False
        mean[:, a] = mu
        var[:, a] = va
        return True

    def _prior_prediction(self, bad: bool) -> GPPrediction:
        tb = self._tables
        H = self._H
        mean = _readonly(np.tile(self._last_valid, (H, 1)))
        var = _readonly(np.tile(tb.prior_var, (H, 1)))
        radius = _readonly(np.sqrt(self._q * var))
        zeros = _readonly(np.zeros(_AXES))
        return GPPrediction(
            self._k_last,
            mean,
            var,
            radius,
            zeros,
            zeros,
            zeros,
            zeros,
            False,
            True,
            self._fitted,
            self._fit_failed,
            bad,
            False,
            (0, 0),
            self._fit_count,
            tb.hyper,
        )

    def _fallback_prediction(self) -> GPPrediction:
        try:
            if not np.isfinite(self._last_valid).all():
                self._last_valid = self._prior_mean.copy()
            return self._prior_prediction(bad=True)
        except Exception:  # noqa: BLE001
            H = self.config.horizon
            z = _readonly(np.zeros((H, _AXES)))
            zz = _readonly(np.zeros(_AXES))
            return GPPrediction(
                None,
                z,
                z,
                z,
                zz,
                zz,
                zz,
                zz,
                False,
                True,
                False,
                True,
                True,
                False,
                (0, 0),
                0,
                self._initial_tables.hyper,
            )
