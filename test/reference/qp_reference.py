"""An exact solution of a convex QP, certified by its KKT conditions (test reference).

    min 1/2 z^T P z + q^T z   s.t.  l <= A z <= u

OSQP at eps 1e-10 with polishing only proposes the active set (its multipliers); the
solution is then the exact solution of the equality-constrained KKT system of that
active set, solved by least squares in float64, and it is accepted only if it passes
the optimality conditions of a convex QP: every bound holds, every multiplier has the
sign of its active side, and stationarity P z + q + A^T y = 0 holds. A convex QP has no
other local optimum, so a certified point is the optimum; nothing of the solver under
test (the condensing, DAQP) is used.
"""

from __future__ import annotations

import numpy as np
import osqp
import scipy.sparse as sp


class NotCertified(AssertionError):
    """The KKT check failed (the QP may be infeasible, or the active set guess wrong)."""


def exact_solution(P, q, A, lo, up, tol=1e-9):
    """(z, y) of the QP with P the upper triangle (as OSQP takes it); raises NotCertified."""
    P = sp.csc_matrix(P)
    A = sp.csc_matrix(A)
    solver = osqp.OSQP()
    solver.setup(
        P,
        q,
        A,
        lo,
        up,
        verbose=False,
        eps_abs=1e-10,
        eps_rel=1e-10,
        polishing=True,
        max_iter=400000,
    )
    res = solver.solve(raise_error=False)
    if res.info.status_val not in (1, 2):  # solved, solved inaccurate
        raise NotCertified(f"OSQP: {res.info.status}")
    y_guess = res.y
    P_full = (P + sp.triu(P, 1).T).toarray()
    A_dense = A.toarray()
    scale = max(1.0, float(np.abs(y_guess).max()))
    equality = np.isclose(lo, up, rtol=0.0, atol=1e-12)
    active = equality | (np.abs(y_guess) > 1e-7 * scale)
    rows = np.flatnonzero(active)
    side = np.where(y_guess[rows] >= 0, up[rows], lo[rows])
    side = np.where(equality[rows], up[rows], side)
    n, k = P_full.shape[0], rows.shape[0]
    kkt = np.block([[P_full, A_dense[rows].T], [A_dense[rows], np.zeros((k, k))]])
    rhs = np.concatenate([-q, side])
    sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
    z = sol[:n]
    y = np.zeros(A_dense.shape[0])
    y[rows] = sol[n:]
    _certify(P_full, q, A_dense, lo, up, z, y, equality, tol)
    return z, y


def _certify(P, q, A, lo, up, z, y, equality, tol):
    """Raise NotCertified unless (z, y) satisfy the KKT conditions to ``tol``."""
    Az = A @ z
    scale = 1.0 + np.abs(Az)
    violation = np.maximum(Az - up, lo - Az) / scale
    if violation.max(initial=0.0) > tol:
        raise NotCertified(f"bound violated by {violation.max():.2e}")
    stationarity = P @ z + q + A.T @ y
    if np.abs(stationarity).max() > tol * (1.0 + np.abs(q).max()):
        raise NotCertified(f"stationarity residual {np.abs(stationarity).max():.2e}")
    free = ~equality
    at_up = np.abs(Az - up) <= tol * scale
    at_lo = np.abs(Az - lo) <= tol * scale
    ymax = 1.0 + np.abs(y).max()
    wrong_sign = free & (((y > tol * ymax) & ~at_up) | ((y < -tol * ymax) & ~at_lo))
    if wrong_sign.any():
        raise NotCertified(f"{int(wrong_sign.sum())} multipliers of inactive or wrong sides")
