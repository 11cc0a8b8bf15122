"""GP numerics: robust Cholesky, predictive weights, reference posterior, marginal
likelihood with analytic gradient, and the multi-start hyperparameter fit.

Everything here is a pure function of its arguments (no global state, no wall clock),
so a fit computed in a worker thread or process is bit-identical to the same fit
computed inline.

Conventions: training inputs ``t`` are integer time indices (any origin, only lags
matter), data ``y`` are in A, the hyperparameter vector ``theta`` is the kernel
parameters (``kernel.param_names``) followed by the noise standard deviation
``sigma_n`` [A], all positive; the fit works on ``log(theta)`` within bounds.

Mean handling (``mean``):

* ``'zero'``:     the paper's zero-mean prior on the raw data.
* ``'window'``:   subtract the mean of the training samples, predict, add it back
  (scikit-learn ``normalize_y`` without the scaling). The predictive variance is the
  one of the centred GP (the window mean is treated as known).
* ``'constant'``: a constant mean with a flat prior estimated by generalised least
  squares (Rasmussen & Williams 2006, sec. 2.7); the variance gets the extra term
  ``R^2 / (1^T K^-1 1)`` for the uncertainty of that constant.

All three are linear in the data: ``mu = ref + W (y - ref)`` with a weight matrix
``W`` that depends on the hyperparameters and the input positions only (for
``'window'`` and ``'constant'`` the rows of ``W`` sum to one, so any reference value
``ref`` gives the same result; for ``'zero'`` ``ref = 0``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtri
from scipy.optimize import minimize

__all__ = [
    "MEAN_MODES",
    "FitOutcome",
    "fit_hyperparameters",
    "gp_precision",
    "gp_weights",
    "nlml_and_grad",
    "posterior",
    "robust_cholesky",
]

MEAN_MODES = ("constant", "window", "zero")
_LOG_2PI = math.log(2.0 * math.pi)
_PENALTY = 1e25  # returned by the objective where no Cholesky exists (never in bounds)


def _chol(a: np.ndarray) -> np.ndarray:
    c, info = dpotrf(a, lower=1, clean=1)
    if info != 0:
        raise LinAlgError("not positive definite")
    return c


def cho_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``L L^T x = b`` for a lower Cholesky factor ``L`` (LAPACK potrs)."""
    x, info = dpotrs(L, b, lower=1)
    if info != 0:
        raise LinAlgError(f"potrs failed (info={info})")
    return x


def cho_inverse(L: np.ndarray) -> np.ndarray:
    """The inverse of ``L L^T``: ``L^-T L^-1`` (LAPACK trtri, then one product)."""
    Li, info = dtrtri(L, lower=1)
    if info != 0:
        raise LinAlgError(f"trtri failed (info={info})")
    return Li.T @ Li


def robust_cholesky(a: np.ndarray, max_tries: int = 7) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of ``a``, adding jitter ``10^i * 1e-11 * mean(diag)`` if needed.

    Returns ``(L, jitter)``; raises ``LinAlgError`` if ``a`` is not finite or no
    jitter up to ``1e-11 * 10^(max_tries-1)`` times the mean diagonal helps.
    """
    if not np.isfinite(a).all():
        raise LinAlgError("matrix is not finite")
    try:
        return _chol(a), 0.0
    except LinAlgError:
        pass
    scale = float(np.mean(np.diag(a)))
    if not (scale > 0.0):
        scale = 1.0
    eye = np.eye(a.shape[0])
    for i in range(max_tries):
        jitter = scale * 1e-11 * 10.0**i
        try:
            return _chol(a + jitter * eye), jitter
        except LinAlgError:
            continue
    raise LinAlgError("matrix is not positive definite even with jitter")


def _lags(t_a: np.ndarray, t_b: np.ndarray) -> np.ndarray:
    return np.asarray(t_a, dtype=float)[:, None] - np.asarray(t_b, dtype=float)[None, :]


def gp_weights(
    kernel,
    p: np.ndarray,
    sigma_n: float,
    t_train: np.ndarray,
    t_test: np.ndarray,
    mean: str = "constant",
    noisy: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Predictive weights ``W`` (T, m) and variances (T,) for training inputs ``t_train``.

    The predictive mean at ``t_test`` is ``ref + W @ (y - ref)`` (see module doc); the
    variance is of the latent function, plus ``sigma_n^2`` if ``noisy`` (i.e. of a
    new measurement). Raises ``LinAlgError`` if the kernel matrix cannot be factorised.
    """
    t_train = np.asarray(t_train)
    t_test = np.asarray(t_test)
    m = t_train.shape[0]
    D = _lag_matrix(t_train, t_train)
    Ds = _lag_matrix(t_train, t_test)
    if D is None or Ds is None:  # non-integer inputs: evaluate the kernel elementwise
        K = kernel(_lags(t_train, t_train), p)
        Ks = kernel(_lags(t_train, t_test), p)
        c0 = float(kernel(np.zeros(1), p)[0])
    else:  # stationary kernel on integer lags: one evaluation per distinct lag
        lmax = max(int(D.max()), int(Ds.max()) if Ds.size else 0)
        cvec = kernel(np.arange(lmax + 1, dtype=float), p)
        K, Ks, c0 = cvec[D], cvec[Ds], float(cvec[0])
    K[np.diag_indices(m)] += sigma_n * sigma_n
    L, _ = robust_cholesky(K)
    V = cho_solve(L, Ks)  # (m, T): K^-1 k_*
    var = c0 - np.einsum("mt,mt->t", Ks, V)
    W = V.T.copy()
    if mean == "window":
        W += ((1.0 - V.sum(axis=0)) / m)[:, None]
    elif mean == "constant":
        g = cho_solve(L, np.ones(m))
        s = float(g.sum())
        R = 1.0 - V.sum(axis=0)
        W += (R / s)[:, None] * g[None, :]
        var = var + R * R / s
    elif mean != "zero":
        raise ValueError(f"mean must be one of {MEAN_MODES}, got {mean!r}")
    var = np.maximum(var, 0.0)
    if noisy:
        var = var + sigma_n * sigma_n
    return W, var


def gp_precision(
    kernel,
    p: np.ndarray,
    sigma_n: float,
    t_train: np.ndarray,
    mean: str = "constant",
) -> np.ndarray:
    """The matrix ``P`` with which the predictor is a plain GP: ``C^-1`` for ``'zero'``,
    ``C^-1 - g g^T / s`` (``g = C^-1 1``, ``s = 1^T g``) for ``'constant'`` (the limit of
    ``(C + B 1 1^T)^-1`` for a constant of prior variance ``B -> inf``).

    With it, dropping the samples ``J`` from a precomputed predictor is exact and cheap
    (no refactorisation): the missing values are replaced by their conditional mean
    ``y_J = -(P_JJ)^-1 P_J,-J y_-J`` and the variance grows by
    ``w_J^T (P_JJ)^-1 w_J`` (``w`` the full-window weights). ``'window'`` is not a GP
    model (the plain average is not the conditional mean): no ``P``.
    """
    if mean not in ("zero", "constant"):
        raise ValueError(f"gp_precision needs mean 'zero' or 'constant', got {mean!r}")
    t_train = np.asarray(t_train)
    D = _lag_matrix(t_train, t_train)
    if D is None:
        K = kernel(_lags(t_train, t_train), p)
    else:
        K = kernel(np.arange(int(D.max()) + 1, dtype=float), p)[D]
    K[np.diag_indices(t_train.shape[0])] += sigma_n * sigma_n
    L, _ = robust_cholesky(K)
    P = cho_inverse(L)
    if mean == "constant":
        g = P.sum(axis=1)
        P = P - np.outer(g / g.sum(), g)
    return 0.5 * (P + P.T)


def posterior(
    kernel,
    p: np.ndarray,
    sigma_n: float,
    t_train: np.ndarray,
    y: np.ndarray,
    t_test: np.ndarray,
    mean: str = "constant",
    noisy: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Reference dense GP prediction (mean, variance) at ``t_test``; 1-D ``y`` [A].

    The textbook form (paper eq. (posteriorfun), predictive posterior): with
    ``C = K + sigma_n^2 I``, ``mu* = m + k*^T C^-1 (y - m)`` and
    ``sigma*^2 = c(0) - k*^T C^-1 k*`` (+ ``sigma_n^2`` if ``noisy``). Solved with a
    general LU solve, independently of :func:`gp_weights`; used as the test oracle
    and for occasional off-line use, not in the control loop.
    """
    y = np.asarray(y, dtype=float)
    t_train = np.asarray(t_train)
    n = y.shape[0]
    C = kernel(_lags(t_train, t_train), p) + (sigma_n * sigma_n) * np.eye(n)
    Ks = kernel(_lags(t_train, t_test), p)
    c0 = float(kernel(np.zeros(1), p)[0])
    ones = np.ones(n)
    extra = 0.0
    if mean == "zero":
        mval = 0.0
    elif mean == "window":
        mval = float(np.mean(y))
    elif mean == "constant":
        ci1 = np.linalg.solve(C, ones)
        mval = float(ci1 @ y / (ones @ ci1))
    else:
        raise ValueError(f"mean must be one of {MEAN_MODES}, got {mean!r}")
    alpha = np.linalg.solve(C, y - mval)
    mu = mval + Ks.T @ alpha
    CiKs = np.linalg.solve(C, Ks)
    var = c0 - np.sum(Ks * CiKs, axis=0)
    if mean == "constant":
        R = 1.0 - ones @ CiKs
        extra = R * R / (ones @ np.linalg.solve(C, ones))
    var = np.maximum(var + extra, 0.0)
    if noisy:
        var = var + sigma_n * sigma_n
    return mu, var


def _lag_matrix(t_a: np.ndarray, t_b: np.ndarray) -> np.ndarray | None:
    """Integer |lags| between integer inputs, or None if the inputs are not integers."""
    ta, tb = np.asarray(t_a), np.asarray(t_b)
    if not (np.issubdtype(ta.dtype, np.integer) and np.issubdtype(tb.dtype, np.integer)):
        fa, fb = ta.astype(float), tb.astype(float)
        if not (np.array_equal(fa, np.round(fa)) and np.array_equal(fb, np.round(fb))):
            return None
        ta, tb = fa.astype(np.int64), fb.astype(np.int64)
    return np.abs(ta.astype(np.int64)[:, None] - tb.astype(np.int64)[None, :])


def _prepare(datasets: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[tuple]:
    out = []
    for t, Y in datasets:
        Y = np.asarray(Y, dtype=float)
        if Y.ndim == 1:
            Y = Y[:, None]
        D = _lag_matrix(t, t)
        if D is None:
            raise ValueError("training inputs must be integer time indices")
        if np.unique(np.asarray(t)).shape[0] != D.shape[0]:
            raise ValueError("training inputs must be distinct")
        lmax = int(D.max()) if D.size else 0
        out.append((D, D.ravel(), np.arange(lmax + 1, dtype=float), Y))
    return out


def _nlml_prepared(
    log_theta: np.ndarray, kernel, prepared: list[tuple], restricted: bool = False
) -> tuple[float, np.ndarray]:
    theta = np.exp(np.asarray(log_theta, dtype=float))
    p, sn = theta[:-1], float(theta[-1])
    total = 0.0
    grad = np.zeros(theta.shape[0])
    for D, Dflat, lags, Y in prepared:
        m, c = Y.shape
        cvec = kernel(lags, p)
        C = cvec[D]
        C[np.diag_indices(m)] += sn * sn
        try:
            L, _ = robust_cholesky(C)
        except LinAlgError:
            return _PENALTY, np.zeros(theta.shape[0])
        P = cho_inverse(L)
        if restricted:  # constant mean integrated out: P = C^-1 - g g^T / s
            g = P.sum(axis=1)
            s_ = float(g.sum())
            P = P - np.outer(g / s_, g)
            total += 0.5 * c * math.log(s_) - 0.5 * c * _LOG_2PI
        A = P @ Y
        total += 0.5 * float(np.sum(Y * A)) + c * float(np.sum(np.log(np.diag(L))))
        total += 0.5 * m * c * _LOG_2PI
        M = c * P - A @ A.T
        # tr(M dC) for a stationary kernel: sum over lags of dc(lag) * (sum of M on that lag)
        S = np.bincount(Dflat, weights=M.ravel(), minlength=lags.shape[0])
        for i, dc in enumerate(kernel.grad(lags, p)):
            grad[i] += 0.5 * float(dc @ S)
        grad[-1] += float(np.trace(M)) * sn * sn
    if not (math.isfinite(total) and np.isfinite(grad).all()):
        return _PENALTY, np.zeros(theta.shape[0])
    return total, grad


def nlml_and_grad(
    log_theta: np.ndarray,
    kernel,
    datasets: Sequence[tuple[np.ndarray, np.ndarray]],
    restricted: bool = False,
) -> tuple[float, np.ndarray]:
    """Negative log marginal likelihood and its gradient w.r.t. ``log(theta)``.

    ``datasets`` is a sequence of ``(t, Y)`` with distinct integer inputs ``t`` (m,)
    and data ``Y`` (m, c): c independent realisations sharing the inputs (e.g. the d
    and q axes under shared hyperparameters). The terms of all datasets are summed::

        L = 1/2 tr(Y^T C^-1 Y) + c/2 log|C| + m c/2 log(2 pi),   C = K + sigma_n^2 I
        dL/dlog(theta_i) = 1/2 tr((c C^-1 - A A^T) dC/dlog(theta_i)),  A = C^-1 Y

    ``restricted=True``: the restricted (REML) likelihood, with an unknown constant
    mean integrated out under a flat prior (the model of ``mean='constant'``; also
    used for ``'window'``): ``C^-1`` is replaced by ``P = C^-1 - g g^T / s``
    (``g = C^-1 1``, ``s = 1^T g``) and ``c/2 log s - c/2 log(2 pi)`` is added. Plain
    ML on window-centred data underestimates the amplitude ``h`` on short windows
    (the centring removes the slow part of the variance), which shows as a band
    covering too little; REML does not have that bias.

    The kernel is evaluated once per distinct lag (stationary kernel, integer inputs).
    Where no Cholesky factor exists a large finite penalty with zero gradient is
    returned (cannot happen with sigma_n > 0 bounded away from zero).
    """
    return _nlml_prepared(log_theta, kernel, _prepare(datasets), restricted)


@dataclass(frozen=True)
class FitOutcome:
    """Result of :func:`fit_hyperparameters` (``theta`` in natural units)."""

    theta: np.ndarray
    nlml: float
    success: bool
    n_starts_ok: int
    message: str = ""


def fit_hyperparameters(
    kernel,
    datasets: Sequence[tuple[np.ndarray, np.ndarray]],
    theta0: np.ndarray,
    bounds: np.ndarray,
    *,
    n_restarts: int = 2,
    seed: int | Sequence[int] = 0,
    max_iter: int = 100,
    restricted: bool = False,
) -> FitOutcome:
    """Maximise the log marginal likelihood over ``log(theta)`` within ``bounds``.

    ``restricted``: maximise the REML likelihood instead (see :func:`nlml_and_grad`).

    L-BFGS-B with the analytic gradient, started from ``theta0`` (clipped into the
    bounds; the warm start) and from ``n_restarts`` points drawn uniformly in the
    log-box by ``numpy.random.default_rng(seed)``: deterministic given the seed. The
    start with the lowest objective wins. ``success`` is False (and ``theta`` is
    ``theta0``) if no start produced a finite objective below the penalty value.
    """
    bounds = np.asarray(bounds, dtype=float)
    lo, hi = np.log(bounds[:, 0]), np.log(bounds[:, 1])
    x0 = np.clip(np.log(np.asarray(theta0, dtype=float)), lo, hi)
    rng = np.random.default_rng(seed)
    starts = [x0] + [rng.uniform(lo, hi) for _ in range(int(n_restarts))]
    best_x, best_f, n_ok, msg = None, math.inf, 0, ""
    log_bounds = list(zip(lo, hi, strict=True))
    prepared = _prepare(datasets)
    for xs in starts:
        try:
            res = minimize(
                _nlml_prepared,
                xs,
                args=(kernel, prepared, restricted),
                jac=True,
                method="L-BFGS-B",
                bounds=log_bounds,
                options={"maxiter": int(max_iter)},
            )
        except (ValueError, FloatingPointError, LinAlgError, ArithmeticError) as exc:
            msg = f"{type(exc).__name__}: {exc}"
            continue
        f = float(res.fun)
        if not (math.isfinite(f) and f < _PENALTY and np.isfinite(res.x).all()):
            msg = "non-finite objective"
            continue
        n_ok += 1
        if f < best_f:
            best_x, best_f, msg = np.clip(res.x, lo, hi), f, str(res.message)
    if best_x is None:
        return FitOutcome(
            np.asarray(theta0, dtype=float).copy(), math.inf, False, 0, msg or "no start succeeded"
        )
    theta = np.clip(np.exp(best_x), bounds[:, 0], bounds[:, 1])  # exp(log(b)) may miss b by 1 ulp
    return FitOutcome(theta, best_f, True, n_ok, msg)
