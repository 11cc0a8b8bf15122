"""A high-accuracy solution of a convex QP by an independent solver (test reference).

    min 1/2 z^T P z + q^T z   s.t.  l <= A z <= u

Clarabel (an interior-point method: nothing in common with the active-set DAQP or the
ADMM of OSQP) at gap and feasibility tolerances of 1e-12, on the QP as it is written:
rows with l = u as equalities, every finite bound as a non-negative slack. The result is
accepted only if Clarabel reports it solved and every bound holds to ``tol``.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp

#: bounds at or beyond this are no bounds (OSQP's infinity, as the QP writes them)
_INFINITE = 1e29


class NotSolved(AssertionError):
    """No solution to compare with: infeasible, or not solved to the tolerances."""


def exact_solution(P, q, A, lo, up, tol=1e-9) -> np.ndarray:
    """z of the QP, P its upper triangle (as OSQP takes it); raises NotSolved."""
    P = sp.csc_matrix(P)
    A = sp.csr_matrix(A)
    P_full = sp.csc_matrix(P + sp.triu(P, 1).T)
    equality = np.isclose(lo, up, rtol=0.0, atol=1e-12)
    upper = ~equality & (up < _INFINITE)
    lower = ~equality & (lo > -_INFINITE)
    rows = sp.vstack([A[equality], A[upper], -A[lower]], format="csc")
    rhs = np.concatenate([up[equality], up[upper], -lo[lower]])
    cones = [clarabel.ZeroConeT(int(equality.sum()))]
    if upper.sum() + lower.sum():
        cones.append(clarabel.NonnegativeConeT(int(upper.sum() + lower.sum())))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = 1e-12
    settings.tol_feas = settings.tol_ktratio = 1e-12
    settings.max_iter = 500
    solution = clarabel.DefaultSolver(P_full, q, rows, rhs, cones, settings).solve()
    if str(solution.status) != "Solved":
        raise NotSolved(f"Clarabel: {solution.status}")
    z = np.asarray(solution.x)
    Az = A @ z
    violation = np.maximum(Az - up, lo - Az) / (1.0 + np.abs(Az))
    if violation.max(initial=0.0) > tol:
        raise NotSolved(f"a bound is violated by {violation.max():.1e}")
    return z
