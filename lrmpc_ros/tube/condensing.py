"""The condensed form of eq. (OptimFinal): the nominal states eliminated.

The sparse QP (qp.py) has z = [x~_0..x~_N, u~_0..u~_{N-1}, mu] and (N+1) n equality rows:
the nominal model ``x~_{k+1} = A x~_k + B u~_k + E w_bar_k`` and the initial constraint
``x~_0 = x_t - c_S - G mu`` (or ``x~_0 = x_t``). Their block over the states is square
and block lower triangular with identity blocks on the diagonal, so the states are an
affine function of the free variables v = [mu; u~_0..u~_{N-1}] and the equality
right-hand side e (affine in the step data d):

    z = T v + s,   s = S e.

Substituting gives the condensed QP, with the same optimum and the same constraints:

    min 1/2 v^T H v + f^T v     H = T^T P T,  f = T^T (P s + q)
    s.t. |mu| bounds (simple bounds on the first n_aux variables)
         l_i - a_i^T s <= a_i^T T v <= u_i - a_i^T s   (every other inequality row i).

Rows that bound nothing on either side (both bounds infinite for every d) are dropped.
Everything is linear in the sparse vectors (q, l, u), so the condensing folds into the
per-step map y = y0 + M_y d (qp.py): :meth:`Condensing.vectors` is applied to y0 and to
every column of M_y once. The terminal scale theta, added to the sparse upper bound of
the terminal rows, is added to the same rows here.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

__all__ = ["Condensing"]


class Condensing:
    """Elimination z = T v + S e of the sparse QP (P, A) with its row blocks.

    P: sparse upper triangle of the cost; A: sparse constraint matrix; rows: the row
    blocks of A by name ('dyn', 'init', 'mu', 'x', 'u', 'term'); n_x: number of state
    variables (the first n_x entries of z); n_aux: number of mu (the last entries);
    unbounded_rows: boolean mask of the rows of A whose bounds are infinite for every d.
    """

    def __init__(self, P, A, rows: dict[str, slice], n_x: int, n_aux: int, unbounded_rows):
        A = sp.csr_matrix(A)
        n_z = A.shape[1]
        n_u = n_z - n_x - n_aux
        # the equality rows, x~_0 first: then their state block is unit lower triangular
        eq_rows = np.concatenate([np.arange(A.shape[0])[rows[name]] for name in ("init", "dyn")])
        if eq_rows.shape[0] != n_x:
            raise ValueError("the equality rows must determine the states (one per state)")
        eq = np.zeros(A.shape[0], dtype=bool)
        eq[eq_rows] = True
        aux = np.zeros(A.shape[0], dtype=bool)
        if "mu" in rows:
            aux[rows["mu"]] = True
        # free variables v = [mu; u]: their positions in z
        free = np.concatenate([np.arange(n_x + n_u, n_z), np.arange(n_x, n_x + n_u)])
        A_eq = A[eq_rows].toarray()
        A_x = A_eq[:, :n_x]
        if not np.allclose(np.triu(A_x, 1), 0.0) or not np.allclose(np.diag(A_x), 1.0):
            raise ValueError("the state block of the equality rows must be unit lower triangular")
        solve = sla.solve_triangular
        S_x = solve(A_x, np.eye(n_x), lower=True, unit_diagonal=True)
        T = np.zeros((n_z, free.shape[0]))
        T[:n_x] = -S_x @ A_eq[:, free]
        T[free, np.arange(free.shape[0])] = 1.0
        S = np.zeros((n_z, n_x))
        S[:n_x] = S_x
        #: the sparse cost matrix in full (not only its upper triangle), dense
        self.P_full = (P + sp.triu(P, 1).T).toarray()
        self.T, self.S = T, S
        self.H = T.T @ self.P_full @ T
        self.H = 0.5 * (self.H + self.H.T)
        ineq = np.flatnonzero(~eq & ~aux & ~np.asarray(unbounded_rows, dtype=bool))
        self._eq_rows = eq_rows
        self._aux_rows = np.flatnonzero(aux)
        self._ineq_rows = ineq
        A_in = A[ineq].toarray()
        self._A_in = A_in
        #: the general rows a_i^T T v (the simple bounds on mu come first in the vectors)
        self.A = A_in @ T
        self._free = free
        self.n_aux = n_aux
        self.n_v = free.shape[0]
        self.n_bounds = n_aux + ineq.shape[0]

    def row_positions(self, sparse_rows: slice) -> np.ndarray:
        """Where the sparse rows (a slice of A's rows) sit in the condensed bounds."""
        positions = np.full(self._ineq_rows.max(initial=-1) + 1, -1)
        positions[self._ineq_rows] = self.n_aux + np.arange(self._ineq_rows.shape[0])
        kept = positions[sparse_rows]
        if (kept < 0).any():
            raise ValueError("a row asked for was eliminated or dropped")
        return kept

    def offset(self, lower) -> np.ndarray:
        """s = S e: z at v = 0, for the sparse lower bounds (e = the equality rows)."""
        return self.S @ lower[self._eq_rows]

    def vectors(self, q, lower, upper):
        """(f, lower_c, upper_c, s) of the condensed QP for the sparse (q, l, u); linear.

        lower_c, upper_c: the mu bounds, then the general rows. Infinite sparse bounds
        stay as they are (the caller keeps them constant).
        """
        s = self.offset(lower)
        f = self.T.T @ (self.P_full @ s + q)
        shift = self._A_in @ s
        lo = np.concatenate([lower[self._aux_rows], lower[self._ineq_rows] - shift])
        up = np.concatenate([upper[self._aux_rows], upper[self._ineq_rows] - shift])
        return f, lo, up, s

    def infinite_bounds(self, lower, upper, infinity: float):
        """Masks (lower_c, upper_c) of the condensed bounds that are infinite."""
        rows = np.concatenate([self._aux_rows, self._ineq_rows])
        return np.abs(lower[rows]) >= 0.5 * infinity, np.abs(upper[rows]) >= 0.5 * infinity

    def full(self, v, s) -> np.ndarray:
        """z = T v + s."""
        z = self.T @ v
        z += s
        return z

    def free_variables(self, z) -> np.ndarray:
        """v of a sparse z (its mu and u entries)."""
        return z[self._free]
