"""Steady state and terminal set X_f (Lemma 1, Theorem 1).

Terminal law (Lemma 1, extended with a disturbance mean): ``u = u_r + K (x - x_r)``
where ``(x_r, u_r)`` solves ``x_r = A x_r + B u_r + E w_bar``, ``C x_r = r``. Lemma 1's
``u_r = B^+(r - A r)`` is the special case w_bar = 0 with the full state as output;
adding ``E w_bar`` (the predicted load current) is what makes the tracking offset-free
(paper README item 2). The nominal error ``xi = x~ - x_r`` then obeys ``xi+ = A_K xi``.

Terminal set. ``O = {xi : D xi <= 1}`` is the maximal positively invariant set of
``xi+ = A_K xi`` inside ``{H xi <= b_ref}`` (H: the state rows and the input rows
composed with K, b_ref: the tightened bounds seen from a design operating point),
computed by the finite-determination algorithm of Gilbert and Tan (1991) with LPs.
Every scaled copy ``theta O`` (theta >= 0) is invariant too (A_K O in O). At every step

    X_f = theta_t O,   theta_t = min_i b_i(t) / h_O(H_i),

where ``b_i(t)`` is the distance of the *current* steady state (x_r, u_r) to the
*current* tightened bound of row i; hence ``x_r + X_f`` is inside the tightened state
set, the terminal law keeps ``u`` inside the tightened input set, and the set is
invariant whatever the reference, the disturbance mean or the LRMPC margins are. In
the QP it is the linear rows ``D (x~_N - x_r) <= theta_t`` (only the right-hand side
changes). If ``theta_t < 0`` the steady state itself violates the tightened constraints
(the reference is not admissible): theta is clipped to 0 (x~_N = x_r) and the QP
reports infeasibility, which triggers the fallback.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from lrmpc_ros.tube.sets import Polytope, as_array

__all__ = ["ScaledTerminalSet", "maximal_invariant_set", "steady_state_operator"]


def steady_state_operator(A, B, E, C):
    """Linear maps with x_r = Gxr r + Gxw w_bar, u_r = Gur r + Guw w_bar.

    Solves ``[I - A, -B; C, 0] [x_r; u_r] = [E w_bar; r]``. The matrix must have full
    row rank n + p (every reference reachable, e.g. p = m and no transmission zero at
    1); with p < m the minimum-norm steady state is returned. Raises ValueError otherwise.
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    E = as_array(E, "E", (n, None))
    C = as_array(C, "C", (None, n))
    m, q, p = B.shape[1], E.shape[1], C.shape[0]
    M = np.block([[np.eye(n) - A, -B], [C, np.zeros((p, m))]])
    if np.linalg.matrix_rank(M) < n + p:
        raise ValueError(
            "steady state not defined for every reference: [I - A, -B; C, 0] must have full "
            f"row rank {n + p} (p <= m outputs, no transmission zero at z = 1)"
        )
    Minv = np.linalg.pinv(M)
    rhs_w = np.vstack([E, np.zeros((p, q))])
    rhs_r = np.vstack([np.zeros((n, p)), np.eye(p)])
    Sw, Sr = Minv @ rhs_w, Minv @ rhs_r
    return Sr[:n], Sw[:n], Sr[n:], Sw[n:]


def _lp_max(c, F, f):
    """max c^T x s.t. F x <= f: (value, status) with value=+inf if unbounded."""
    res = linprog(-c, A_ub=F, b_ub=f, bounds=[(None, None)] * F.shape[1], method="highs")
    if res.status == 0:
        return -res.fun
    if res.status == 3:
        return np.inf
    if res.status == 2:
        raise ValueError("constraint set is empty")
    raise RuntimeError(f"LP failed: {res.message}")


def maximal_invariant_set(A, H, b, k_max: int = 200, tol: float = 1e-9):
    """O_inf = {x : H A^k x <= b, k >= 0} for Schur A (Gilbert-Tan), as (Polytope, k*).

    Adds the rows of H A^{k+1} that are not implied by the current set until none is
    (then O_k = O_inf: finitely determined). b > 0 is required (0 in the interior).
    Raises RuntimeError if k_max is reached.
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    H = as_array(H, "H", (None, n))
    b = as_array(b, "b", (H.shape[0],))
    if (b <= 0).any():
        raise ValueError("b must be > 0 (the origin must be interior)")
    F, f = H.copy(), b.copy()
    Ak = np.eye(n)
    for k in range(k_max):
        Ak = Ak @ A
        rows = H @ Ak
        new = [
            i for i in range(rows.shape[0]) if _lp_max(rows[i], F, f) > b[i] + tol * max(1.0, b[i])
        ]
        if not new:
            return Polytope(F, f).remove_redundant(), k
        F = np.vstack([F, rows[new]])
        f = np.concatenate([f, b[new]])
    raise RuntimeError(f"maximal invariant set not determined within k_max={k_max} steps")


class ScaledTerminalSet:
    """X_f = theta O for the error xi = x~_N - x_r; see the module docstring.

    Parameters: A_K (n, n) Schur; H (r, n) one-sided constraint rows in xi-space (state
    rows and input rows times K); b_ref (r,) > 0 the design right-hand sides.

    Attributes: ``D`` (k, n) rows of O = {D xi <= 1}; ``h`` (r,) support values
    h_O(H_i) (> 0); ``k_star`` determination index.
    """

    def __init__(self, A_K, H, b_ref, k_max: int = 200):
        H = as_array(H, "H", (None, None))
        b_ref = as_array(b_ref, "b_ref", (H.shape[0],))
        inv_set, k_star = maximal_invariant_set(A_K, H, b_ref, k_max=k_max)
        if (inv_set.f <= 0).any():
            raise RuntimeError("terminal set: origin not interior")
        self.D = inv_set.F / inv_set.f[:, None]
        self.k_star = k_star
        ones = np.ones(self.D.shape[0])
        self.h = np.array([_lp_max(Hi, self.D, ones) for Hi in H])
        if not (np.isfinite(self.h).all() and (self.h > 0).all()):
            raise RuntimeError("terminal set: constraint rows must be bounded and non-trivial on O")
        self.inv_h = 1.0 / self.h
        self.H = H

    def theta(self, b) -> float:
        """Largest scaling with theta O inside {H xi <= b} (clipped at 0)."""
        return max(0.0, float(np.min(np.asarray(b) * self.inv_h)))
