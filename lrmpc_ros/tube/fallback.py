"""What a step applies when the QP fails: Theorem 1's candidate, else the ancillary law.

1. **Candidate** (eq. (nextsol)): the last accepted plan shifted by one step, with the
   terminal law of *that* plan appended, ``u~_N = u_r,N + K (x~_N - x_r,N)`` (Lemma 1,
   its own reference and w_bar), so it is exactly the feasible continuation of Theorem 1
   even if r or w_bar changed since. Applied as ``u = u~_1 + K (x_t - x~_1)`` if it is
   finite and ``x_t - x~_1`` lies in the interval hull of that plan's tube S (a
   disturbance outside W voids the guarantee). It becomes the stored plan, so it can be
   shifted again, indefinitely (the terminal law keeps it in X_f).
2. **Ancillary law**: ``u_r + K (x_t - x_r)`` around the current steady state, saturated
   to U (clipped for a box, scaled radially towards the Chebyshev centre for a polytope).
"""

from __future__ import annotations

import numpy as np

from lrmpc_ros.tube.design import TubeDesign
from lrmpc_ros.tube.qp import QPSolution
from lrmpc_ros.tube.sets import Box, Polytope

__all__ = ["Fallbacks"]


class Fallbacks:
    """The stored plan of the last accepted solve and the two fallback laws.

    candidate_tol: relative slack (plus the design's backoff) of the tube check.
    """

    def __init__(self, design: TubeDesign, candidate_tol: float):
        self._design = design
        self._tol = (candidate_tol + design.tightening.backoff) * design.sx
        U = design.constraints.u
        self._u_set = U
        self._u_interior = U.chebyshev_centre()[0] if isinstance(U, Polytope) else None
        self._hw = None
        self._w_last = None
        self.forget()

    def remember(self, solution: QPSolution, w_bar_last, halfwidths) -> None:
        """Store an accepted plan with the w_bar_{N-1} and the half-widths hw = [W_1; L2]
        it used."""
        self._solution = solution
        self._shifted = None
        self._w_last = w_bar_last
        self._hw = halfwidths

    def forget(self) -> None:
        """Drop the stored plan (the next fallback is the ancillary law)."""
        self._solution = None
        self._shifted = None

    def plan(self):
        """(X, U, x_r,N, u_r,N, w_bar_{N-1}) of the stored plan in original units, or None."""
        if self._shifted is not None:
            return self._shifted
        if self._solution is None:
            return None
        return (*self._solution.plan(), self._w_last)

    def candidate(self, x):
        """(u, X, U) of Theorem 1's candidate for the measured state x, or None.

        X, U: the shifted plan (it replaces the stored one); u: its input with the
        feedback on x - X[0], saturated to U.
        """
        plan = self.plan()
        if plan is None:
            return None
        ds = self._design
        X, U, x_rN, u_rN, w_last = plan
        N = ds.N
        u_N = u_rN + ds.K @ (X[N] - x_rN)  # terminal law (Lemma 1)
        x_N1 = ds.A @ X[N] + ds.B @ u_N + ds.E @ w_last
        Xc = np.vstack([X[1:], x_N1])
        Uc = np.vstack([U[1:], u_N])
        e = x - Xc[0]
        ok = bool(np.isfinite(Xc).all() and np.isfinite(Uc).all())
        if ok and ds.tube:
            half = ds.hull_map @ self._hw
            ok = bool((np.abs(e - ds.hull_centre) <= half + self._tol).all())
        if not ok:
            return None
        self._shifted = (Xc, Uc, x_rN, u_rN, w_last)
        self._solution = None
        return self.saturate(Uc[0] + ds.K @ e), Xc, Uc

    def ancillary(self, x, x_r, u_r) -> np.ndarray:
        """u_r + K (x - x_r) saturated to U; drops the stored plan."""
        u = self.saturate(u_r + self._design.K @ (x - x_r))
        if not np.isfinite(u).all():  # cannot happen with finite data; last resort
            m = self._design.m
            u = np.zeros(m) if self._u_set is None else self.saturate(np.zeros(m))
        self.forget()
        return u

    def saturate(self, u) -> np.ndarray:
        """u inside U: clipped for a box, scaled radially towards the Chebyshev centre."""
        U = self._u_set
        if U is None:
            return u
        if isinstance(U, Box):
            return np.clip(u, U.lo, U.hi)
        c = self._u_interior
        dlt = u - c
        Fd = U.F @ dlt
        slack = U.f - U.F @ c
        pos = Fd > 0
        lam = 1.0 if not pos.any() else min(1.0, float(np.min(slack[pos] / Fd[pos])))
        return c + max(lam, 0.0) * dlt
