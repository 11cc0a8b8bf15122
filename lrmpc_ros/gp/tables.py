"""Precomputed prediction tables: why a step of the estimator costs ~24 us.

With a stationary kernel and uniform sampling, the kernel matrix of a full window is
the same at every step until the hyperparameters change. So at each fit the predictor
of eq. (posteriorfun) is computed once, per axis, for the window positions
``-n+1..0`` and the offsets ``1..H``: the weights ``W[h] = (K + sigma_n^2 I)^-1 k_h``
with the mean handling folded in (GLS: ``W = V + R g^T / s``, see
:func:`lrmpc_ros.gp.fit.gp_weights`), the data-independent variances and chi-square
radii, and the precision matrix ``P`` (:func:`lrmpc_ros.gp.fit.gp_precision`). A step
on a full window is then ``ref + W (y - ref)``: one small matrix-vector product per
axis, no factorisation. A window with a few missing samples downdates the same tables
exactly (:meth:`PredictionTables.downdated_axis`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError

from .config import GPConfig
from .fit import gp_precision, gp_weights
from .prediction import AXES, GPHyperparameters, readonly

__all__ = ["PredictionTables", "build_tables"]


@dataclass(frozen=True)
class PredictionTables:
    """Fast-path tables for one hyperparameter set per axis (arrays read-only).

    thetas : per axis, the hyperparameters (kernel parameters, then sigma_n).
    W : (2, H, n) predictive weights of the window positions, per axis.
    var, radius : (H, 2) predictive variance [A^2] and chi-square radius [A] of a full
        window.
    prior_var : (2,) prior variance c(0) + sigma_n^2 [A^2] (a stale axis).
    hyperparameters : per axis, the named values.
    P : (2, n, n) precision matrices for the missing-sample downdate (None for mean
        ``'window'``, which is not a GP model).
    recent : per axis, for m = 1..n-1 (index m-1), the weights (H, m) and variances (H,)
        of a window whose only valid samples are its newest m (start-up, a change-point
        restart): the exact GP of those samples, computed with the tables (in the refit
        worker) instead of one Cholesky per control step; None where it has no Cholesky
        factor (that axis is then stale, as the exact path would find).
    """

    thetas: tuple[np.ndarray, np.ndarray]
    W: np.ndarray
    var: np.ndarray
    radius: np.ndarray
    prior_var: np.ndarray
    hyperparameters: tuple[GPHyperparameters, GPHyperparameters]
    P: np.ndarray | None = None
    recent: tuple[tuple[tuple[np.ndarray, np.ndarray] | None, ...], ...] = ((), ())

    def make_readonly(self) -> PredictionTables:
        """Itself with read-only arrays (arrays unpickled from a worker process are not)."""
        for arr in (self.W, self.var, self.radius, self.prior_var, self.P):
            if arr is not None:
                arr.flags.writeable = False
        for axis in self.recent:
            for pair in axis:
                for arr in pair or ():
                    arr.flags.writeable = False
        return self

    def full_window_mean(self, values: np.ndarray, shift: bool) -> np.ndarray:
        """(H, 2) mean of both axes from a full window ``values`` (n, 2) [A]; ``shift``:
        weights that sum to one, applied around the newest sample."""
        if shift:
            ref = values[-1]
            d = values - ref
            return ref + np.matmul(self.W, d.T[:, :, None])[:, :, 0].T
        return np.matmul(self.W, values.T[:, :, None])[:, :, 0].T

    def axis_mean(self, a: int, values: np.ndarray, shift: bool) -> np.ndarray:
        """(H,) mean of axis ``a`` from its full window ``values`` (n,) [A]."""
        ref = values[-1] if shift else 0.0
        return ref + self.W[a] @ (values - ref)

    def downdated_axis(
        self, a: int, idx: np.ndarray, values: np.ndarray, valid: np.ndarray, shift: bool
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Mean and variance (H,) of axis ``a`` whose window misses the samples ``~valid``
        (``idx``: the valid positions), exactly and without refactorisation: the missing
        values are replaced by their conditional mean ``y_J = -(P_JJ)^-1 P_J,-J y_-J`` and
        the variance grows by ``w_J^T (P_JJ)^-1 w_J``. None if ``P_JJ`` is singular or the
        result is not finite."""
        J = np.flatnonzero(~valid)
        P, W = self.P[a], self.W[a]
        ref = values[idx[-1]] if shift else 0.0
        d = values - ref
        d[J] = 0.0
        PJJ = P[np.ix_(J, J)]
        rhs = P[J] @ d
        WJ = W[:, J]
        try:
            if J.shape[0] == 1:
                pjj = PJJ[0, 0]
                if not pjj > 0.0:
                    return None
                d[J] = -rhs / pjj
                dv = WJ[:, 0] * WJ[:, 0] / pjj
            else:
                sol = np.linalg.solve(PJJ, np.column_stack([rhs, WJ.T]))
                d[J] = -sol[:, 0]
                dv = np.einsum("hm,mh->h", WJ, sol[:, 1:])
        except np.linalg.LinAlgError:
            return None
        mu = ref + W @ d
        va = self.var[:, a] + np.maximum(dv, 0.0)
        if not (np.isfinite(mu).all() and np.isfinite(va).all()):
            return None
        return mu, va


def build_tables(cfg: GPConfig, kernel, thetas, q: float) -> PredictionTables:
    """The tables of ``thetas`` (per axis) for the window and horizon of ``cfg``; ``q`` is
    chi2.ppf(confidence, chi2_dof). Raises LinAlgError if they are not finite."""
    n, H = cfg.window, cfg.horizon
    t_train = np.arange(-n + 1, 1)
    t_test = np.arange(1, H + 1)
    W = np.empty((AXES, H, n))
    var = np.empty((H, AXES))
    prior_var = np.empty(AXES)
    P = None if cfg.mean == "window" else np.empty((AXES, n, n))
    names = kernel.param_names + ("sigma_n",)
    hyper = []
    recent = []
    for a in range(AXES):
        th = np.asarray(thetas[a], dtype=float)
        Wa, va = gp_weights(
            kernel, th[:-1], float(th[-1]), t_train, t_test, cfg.mean, cfg.noisy_prediction
        )
        recent.append(_recent_weights(cfg, kernel, th, t_test))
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
    thetas = tuple(readonly(np.array(t, dtype=float)) for t in thetas)
    return PredictionTables(
        thetas,
        readonly(W),
        readonly(var),
        readonly(radius),
        readonly(prior_var),
        tuple(hyper),
        None if P is None else readonly(P),
        tuple(recent),
    )


def _recent_weights(cfg: GPConfig, kernel, theta: np.ndarray, t_test: np.ndarray) -> tuple:
    """(W, var) of the newest m = 1..n-1 samples of the window, as the exact path of
    :class:`lrmpc_ros.gp.window_posterior.WindowPredictor` would compute them (the same
    call with the same arguments: bit for bit); None where that call raises."""
    out = []
    for m in range(1, cfg.window):
        try:
            W_m, var_m = gp_weights(
                kernel,
                theta[:-1],
                float(theta[-1]),
                np.arange(-m + 1, 1),
                t_test,
                cfg.mean,
                cfg.noisy_prediction,
            )
        except (LinAlgError, ValueError, FloatingPointError):
            out.append(None)
            continue
        out.append((readonly(W_m), readonly(var_m)))
    return tuple(out)
