"""Estimate of the true filter's L_f and C_f from the realised periods (beyond the paper).

The controllers predict with the nominal filter; the true one is off by
theta = (dR/R, dL/L, dC/C), anywhere in the uncertainty box |theta_i| <= box_i. Over a
period the delay-augmented model of the filter nominal (1 + theta) predicts the filter
rows (v_d, v_q, i_fd, i_fq) of

    z(j+1) = A(theta) z(j) + B(theta) u(j) + E(theta) w_bar_true(j) + w_2(j; theta),

w_bar_true(j) the realised per-interval load current (the preview's map of the measured
samples), w_2 what is left: measurement noise, and what the ZOH map of the current and
the model leave out. The estimate minimises over the last ``window`` periods

    sum_j sum_rows w_2,row(j; theta)^2 / s_row^2 + sum_i (theta_i / box_i)^2,

s_row^2 the mean squared residual of that row at the current iterate (iteratively
reweighted: on the microgrid the voltage rows' residual is 3-11 V where the currents'
is 0.5-1 A, and unweighted the voltages would decide L_f), the second term a Gaussian
prior of standard deviation box_i around the nominal filter (all that is known before
the data). By Gauss-Newton (the ZOH matrices are not linear in theta; derivatives by
forward differences) with backtracking, from the last estimate, the parameters held
that sit on an edge of the box and would leave it. dR is held at 0 (:data:`ESTIMATED`).

The reported spread is the posterior's if w_2 were white. On the microgrid it is not
(measured: errors up to 20 times the spread, docs/preview.md section 6): the estimate is a
diagnostic of how far the plant is from the model, not a calibrated confidence.

ROS-free; :meth:`add` per scored period (a copy into a ring), :meth:`estimate` when
asked (4-14 ms here: every ``mpc.lrmpc_filter_estimate_every`` steps).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.model.lc_filter import delay_augmented_model

__all__ = ["FilterParameterEstimate", "FilterParameterEstimator", "filter_parameters"]

#: the parameters estimated: dL and dC. dR is held at 0: R_f (1.5 mOhm) is not
#: identifiable here (its spread stayed at the prior's 0.1 in every run), and along that
#: flat direction rounding differences of 1e-16 in the data moved it by 1e-8
ESTIMATED = np.array([False, True, True])
#: the filter rows of the delay-augmented state (the stored-input rows are exact)
_FILTER_ROWS = 4
#: step of the forward differences of [A B E] in theta (relative parameter change)
_DIFF_STEP = 1e-5
#: Gauss-Newton stops when no parameter moves by more than this (relative)
_CONVERGED = 1e-6
#: the fractions of a Gauss-Newton step tried, in order, until the cost decreases
_BACKTRACK = (1.0, 0.5, 0.25, 0.125, 0.0625)


def filter_parameters(nominal: DGParameters, theta) -> DGParameters:
    """The DG with R_f, L_f, C_f = nominal (1 + theta) (theta = (dR/R, dL/L, dC/C))."""
    t = np.asarray(theta, dtype=float)
    if t.shape != (3,) or not np.isfinite(t).all() or (t <= -1).any():
        raise ValueError(f"theta must be 3 finite relative deviations > -1, got {theta!r}")
    return dataclasses.replace(
        nominal,
        R_f=nominal.R_f * (1 + float(t[0])),
        L_f=nominal.L_f * (1 + float(t[1])),
        C_f=nominal.C_f * (1 + float(t[2])),
    )


def _box_step(precision, gradient, theta, box) -> np.ndarray:
    """The Newton step precision^-1 gradient for dL and dC (dR stays 0), with the
    parameters held that sit on an edge of the box and would leave it (an active set: a
    clipped joint step is not a descent direction for the others)."""
    held = ~ESTIMATED.copy()
    for _ in range(3):
        free = ~held
        step = np.zeros(3)
        chol = np.linalg.cholesky(precision[np.ix_(free, free)])  # the prior: > 0
        step[free] = np.linalg.solve(chol.T, np.linalg.solve(chol, gradient[free]))
        leaving = free & (((theta >= box) & (step > 0)) | ((theta <= -box) & (step < 0)))
        if not leaving.any():
            return step
        held |= leaving
        if held.all():
            return np.zeros(3)
    return step


def _abe(p: DGParameters) -> np.ndarray:
    m = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
    return np.hstack([m.A, m.B, m.E])[:_FILTER_ROWS]


@dataclasses.dataclass(frozen=True, eq=False)  # arrays: no elementwise ==
class FilterParameterEstimate:
    """theta (3,) in the box, its posterior standard deviations (3,), the periods used (n)
    and the rms residual per filter row at theta (4,) [V, V, A, A]."""

    theta: np.ndarray
    std: np.ndarray
    n: int
    rms_residual: np.ndarray


class FilterParameterEstimator:
    """``add(z0, u0, w_bar, z1)`` per realised period; ``estimate()`` -> theta.

    nominal: the DG's nominal parameters (theta = 0); box (3,): |theta_i| <= box_i, also
    the prior's standard deviations; window: the periods kept (the oldest dropped).
    """

    def __init__(self, nominal: DGParameters, box, window: int, iterations: int = 8):
        self.nominal = nominal
        self.box = np.asarray(box, dtype=float)
        if self.box.shape != (3,) or not np.isfinite(self.box).all() or (self.box <= 0).any():
            raise ValueError(f"box must be 3 finite half-widths > 0, got {box!r}")
        if (self.box >= 1).any():
            raise ValueError(f"box must be below 1 (a parameter > 0), got {box!r}")
        if int(window) != window or window < 3:
            raise ValueError(f"window must be an integer >= 3, got {window!r}")
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
        self.window, self.iterations = int(window), int(iterations)
        width = 6 + 2 + 2  # [z; u; w_bar]
        self._v = np.empty((self.window, width))
        self._z1 = np.empty((self.window, _FILTER_ROWS))
        self.n = 0  # periods added since the last restart (the ring holds min(n, window))
        self._theta = np.zeros(3)  # the last estimate: the next Gauss-Newton's start

    def restart(self) -> None:
        """Forget every period (the last estimate stays the next start)."""
        self.n = 0

    def add(self, z0, u0, w_bar, z1) -> None:
        """One period: z(j) (6,), u(j) (2,), w_bar_true(j) (2,), z(j+1) (6,), all finite."""
        v = np.concatenate([np.asarray(z0, float), np.asarray(u0, float), np.asarray(w_bar, float)])
        z1 = np.asarray(z1, dtype=float).reshape(-1)
        if v.shape != (self._v.shape[1],) or z1.shape[0] < _FILTER_ROWS:
            raise ValueError(
                f"z0, u0, w_bar must stack to {self._v.shape[1]} values and z1 have >= "
                f"{_FILTER_ROWS}; got {v.shape[0]} and {z1.shape}"
            )
        if not (np.isfinite(v).all() and np.isfinite(z1[:_FILTER_ROWS]).all()):
            raise ValueError("z0, u0, w_bar and z1 must be finite")
        i = self.n % self.window
        self._v[i] = v
        self._z1[i] = z1[:_FILTER_ROWS]
        self.n += 1

    def _linearised(self, theta: np.ndarray, V: np.ndarray, Z1: np.ndarray):
        """(residuals (n*4,), their Jacobian in theta (n*4, 3)) at theta; each row is
        weighted by its own residual variance later, so no scaling of the rows."""
        M = _abe(filter_parameters(self.nominal, theta))
        columns = []
        for i in range(3):
            if not ESTIMATED[i]:
                columns.append(np.zeros_like(V[:, :_FILTER_ROWS]))
                continue
            step = np.zeros(3)
            step[i] = _DIFF_STEP
            dM = (_abe(filter_parameters(self.nominal, theta + step)) - M) / _DIFF_STEP
            columns.append(V @ dM.T)
        e = Z1 - V @ M.T  # (n, 4) [V, V, A, A]
        return e.reshape(-1), np.stack(columns, axis=-1).reshape(-1, 3)

    @staticmethod
    def _weights(e: np.ndarray, count: int) -> np.ndarray:
        """1 / (mean squared residual) of each filter row, for every entry of e."""
        return np.tile(1.0 / np.maximum((e.reshape(-1, _FILTER_ROWS) ** 2).mean(0), 1e-16), count)

    def estimate(self) -> FilterParameterEstimate:
        """The posterior mode of theta over the window, clipped to the box (Gauss-Newton
        from the last estimate); 0 with the prior's spread before 3 periods."""
        count = min(self.n, self.window)
        if count < 3:
            return FilterParameterEstimate(np.zeros(3), self.box.copy(), count, np.full(4, np.nan))
        V, Z1 = self._v[:count], self._z1[:count]
        prior = np.diag(1.0 / self.box**2)
        theta = self._theta.copy()
        e, J = self._linearised(theta, V, Z1)
        for _ in range(self.iterations):
            # per filter row its residual variance at the current point (iteratively
            # reweighted: the voltage rows carry more of what no parameter explains than
            # the current rows); a floor keeps the prior from vanishing on exact data
            weight = self._weights(e, count)
            cost = float(e @ (weight * e)) + theta @ prior @ theta
            precision = J.T @ (weight[:, None] * J) + prior
            gradient = J.T @ (weight * e) - prior @ theta
            step = _box_step(precision, gradient, theta, self.box)
            # backtracking: the ZOH matrices are far from linear in L_f over the box
            for shrink in _BACKTRACK:
                # Gauss-Newton outside the box is extrapolation: stay at most at its edge
                trial = np.clip(theta + shrink * step, -self.box, self.box)
                e_t, J_t = self._linearised(trial, V, Z1)
                if float(e_t @ (weight * e_t)) + trial @ prior @ trial <= cost:
                    break
            else:
                break  # no descent along the step: at the optimum to rounding
            moved = np.abs(trial - theta).max()
            theta, e, J = trial, e_t, J_t
            if moved < _CONVERGED:
                break
        self._theta = theta
        weight = self._weights(e, count)
        # dR: not estimated, its spread the prior's
        std = np.sqrt(np.diag(np.linalg.inv(J.T @ (weight[:, None] * J) + prior)))
        rms = np.sqrt((e.reshape(-1, _FILTER_ROWS) ** 2).mean(0))
        return FilterParameterEstimate(theta.copy(), std, count, rms)
