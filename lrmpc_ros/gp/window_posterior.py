"""The GP posterior (eq. (posteriorfun)) of the current window, the cheapest exact way.

Per axis, from the cheapest to the most expensive (all exact, docs/gp.md "Fast path"):

1. full window: the precomputed tables (both axes: one batched product, ``fast_path``);
2. up to max(4, n/8) missing samples: the tables downdated (means ``'constant'``,
   ``'zero'``);
3. otherwise (start-up, many missing samples, after a change point): the exact GP on
   the valid samples: precomputed with the tables when they are the newest m of the
   window (start-up, a change-point restart), else one small Cholesky;
4. no valid sample (or no finite result): ``stale``, the last valid value with the
   prior variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgError

from .config import GPConfig
from .fit import gp_weights
from .prediction import AXES, readonly
from .tables import PredictionTables
from .window import SampleWindow

__all__ = ["WindowPosterior", "WindowPredictor"]


@dataclass(frozen=True)
class WindowPosterior:
    """mean, var, radius (H, 2) read-only [A, A^2, A]; valid samples per axis; flags."""

    mean: np.ndarray
    var: np.ndarray
    radius: np.ndarray
    n_samples: tuple[int, int]
    fast_path: bool
    stale: bool


class WindowPredictor:
    """Evaluates the posterior of a :class:`SampleWindow` with :class:`PredictionTables`.

    ``q`` is chi2.ppf(confidence, chi2_dof): radius = sqrt(q var).
    """

    def __init__(self, cfg: GPConfig, kernel, q: float) -> None:
        self._cfg = cfg
        self._kernel = kernel
        self._q = q
        self._n = cfg.window
        self._offsets = np.arange(1, cfg.horizon + 1)
        # means 'constant' and 'window' have weights that sum to one: applied around the
        # newest sample, a constant signal is predicted exactly
        self._shift = cfg.mean != "zero"
        # up to this many missing samples in the window: downdate the precomputed
        # predictor (exact, O(n m + m^3)); more (start-up): the exact GP on the valid ones
        self._max_downdate = max(4, cfg.window // 8)

    def predict(self, window: SampleWindow, tables: PredictionTables, k: int) -> WindowPosterior:
        """The posterior for ``k+1..k+H`` given the window up to ``k``."""
        n = self._n
        values = window.latest(n)[0]
        full = (window.is_full(0, k), window.is_full(1, k))
        if full[0] and full[1]:
            mean = tables.full_window_mean(values, self._shift)
            return _guarded(window.last_valid, mean, tables.var, tables.radius, (n, n), True, False)
        valid = window.prediction_mask(k)
        H = self._offsets.shape[0]
        mean = np.empty((H, AXES))
        var = np.empty((H, AXES))
        n_samples = []
        stale = False
        for a in range(AXES):
            if full[a]:
                mean[:, a] = tables.axis_mean(a, values[:, a], self._shift)
                var[:, a] = tables.var[:, a]
                n_samples.append(n)
                continue
            idx = np.flatnonzero(valid[:, a])
            n_samples.append(int(idx.shape[0]))
            axis = self._partial_axis(tables, a, idx, values[:, a], valid[:, a])
            if axis is None:
                stale = True
                mean[:, a] = window.last_valid[a]
                var[:, a] = tables.prior_var[a]
            else:
                mean[:, a], var[:, a] = axis
        radius = readonly(np.sqrt(self._q * var))
        readonly(var)
        n_valid = (n_samples[0], n_samples[1])
        return _guarded(window.last_valid, mean, var, radius, n_valid, False, stale)

    def _partial_axis(
        self,
        tables: PredictionTables,
        a: int,
        idx: np.ndarray,
        values: np.ndarray,
        valid: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Mean and variance (H,) of axis ``a`` from the valid positions ``idx`` of a window
        that is not full: the downdated tables or the exact GP (None: stale)."""
        n_missing = self._n - idx.shape[0]
        if tables.P is not None and 0 < n_missing <= self._max_downdate:
            axis = tables.downdated_axis(a, idx, values, valid, self._shift)
            if axis is not None:
                return axis
        m = idx.shape[0]
        if m == 0:
            return None
        if m < self._n and tables.recent[a] and idx[0] == self._n - m:  # the newest m only
            pair = tables.recent[a][m - 1]
            if pair is None:
                return None
            W, var = pair
        else:
            theta = tables.thetas[a]
            try:
                W, var = gp_weights(
                    self._kernel,
                    theta[:-1],
                    float(theta[-1]),
                    idx - (self._n - 1),
                    self._offsets,
                    self._cfg.mean,
                    self._cfg.noisy_prediction,
                )
            except (LinAlgError, ValueError, FloatingPointError):
                return None
        y = values[idx]
        ref = y[-1] if self._shift else 0.0
        mu = ref + W @ (y - ref)
        if not (np.isfinite(mu).all() and np.isfinite(var).all()):
            return None
        return mu, var


def _guarded(last_valid, mean, var, radius, n_samples, fast_path, stale) -> WindowPosterior:
    """Never NaN out: an overflowed mean is replaced by the last valid value (stale)."""
    if not np.isfinite(mean).all():
        mean = np.where(np.isfinite(mean), mean, last_valid[None, :])
        stale = True
    return WindowPosterior(readonly(mean), var, radius, n_samples, fast_path, stale)
