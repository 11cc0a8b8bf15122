"""Stage references of the cost that follow the nominal model under the previewed w_bar_k.

The offset-free cost (qp.py) penalises x~_k - x_r,k and u~_k - u_r,k, where (x_r,k, u_r,k)
is the steady state of stage k alone (Lemma 1 with w_bar_k held for ever). When the
disturbance mean w_bar_k varies over the horizon (lrmpc's load-current preview), those
per-stage steady states are no trajectory of x+ = A x + B u + E w_bar: a steady input
u_r,k drives the state to x_r,k only after the transient, and with an input weight much
larger than the state weights (r_u = 400) the plan follows the steady inputs and lets the
states miss the current that a harmonic load draws. It then leaves the preview's
harmonics to the ancillary law K.

:class:`TrajectoryReference` replaces the stage references by the nominal trajectory
closest to them: from x_r,0 (the steady state of stage 0),

    min_{u_0..u_{N-1}}  sum_{k=1..N} ||x_k - x_r,k||_Q^2 + rho sum_{k<N} ||u_k - u_r,k||_R^2
    s.t.  x_{k+1} = A x_k + B u_k + E w_bar_k,

with the MPC's own Q and R; rho (``reference_input_weight``) keeps the problem well
posed: rho -> 0 is the exact inversion of the sampled LC filter, whose sampling zero near
-1 makes it ring at the Nyquist rate. For a constant w_bar the steady states are a
trajectory and are returned unchanged (up to rounding). The map is linear in
(x_r, u_r, w_bar) and built once; the QP tabulates it with the rest of its data, so it
costs nothing per step. Only the stage cost uses it: the terminal ingredients (x_r,N,
u_r,N, X_f) and the fallbacks keep the steady states of Lemma 1.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["TrajectoryReference"]


class TrajectoryReference:
    """Linear map (X_r, U_r, W) -> stage references that are a trajectory of (A, B, E).

    A (n, n), B (n, m), E (n, q): the model; Q (n, n) >= 0, R (m, m) > 0: the stage
    weights; N >= 1: the horizon; rho > 0: the relative weight of the input's deviation.
    All in one set of coordinates (the QP uses its scaled ones).
    """

    def __init__(self, A, B, E, Q, R, N: int, rho: float):
        A, B, E, Q, R = (np.asarray(a, dtype=float) for a in (A, B, E, Q, R))
        n, m = B.shape
        if A.shape != (n, n) or E.shape[0] != n or Q.shape != (n, n) or R.shape != (m, m):
            raise ValueError(
                f"A, B, E, Q, R must be (n, n), (n, m), (n, q), (n, n), (m, m); got "
                f"{A.shape}, {B.shape}, {E.shape}, {Q.shape}, {R.shape}"
            )
        if int(N) != N or N < 1:
            raise ValueError(f"N must be an integer >= 1, got {N!r}")
        if not (np.isfinite(rho) and rho > 0):
            raise ValueError(f"rho (reference_input_weight) must be finite and > 0, got {rho!r}")
        N = int(N)
        self.A, self.B, self.E, self.N = A, B, E, N
        q = E.shape[1]
        # x_k = A^k x_0 + sum_{j<k} A^(k-1-j) (B u_j + E w_j), k = 1..N
        powers = [np.eye(n)]
        for _ in range(N):
            powers.append(A @ powers[-1])
        Phi_u = np.zeros((N * n, N * m))
        Phi_w = np.zeros((N * n, N * q))
        Phi_0 = np.vstack(powers[1:])
        for k in range(1, N + 1):
            rows = slice((k - 1) * n, k * n)
            for j in range(k):
                Phi_u[rows, j * m : (j + 1) * m] = powers[k - 1 - j] @ B
                Phi_w[rows, j * q : (j + 1) * q] = powers[k - 1 - j] @ E
        Qb = np.kron(np.eye(N), Q)
        Rb = rho * np.kron(np.eye(N), R)
        H = Phi_u.T @ Qb @ Phi_u + Rb
        try:
            factor = sla.cho_factor(H)
        except np.linalg.LinAlgError as exc:
            raise ValueError("the reference fit's Hessian is not positive definite") from exc
        G = Phi_u.T @ Qb
        # u = H^-1 (G (x_r,1..N - Phi_0 x_0 - Phi_w w) + Rb u_r)
        self._Ux = sla.cho_solve(factor, G)
        self._U0 = -self._Ux @ Phi_0
        self._Uw = -self._Ux @ Phi_w
        self._Uu = sla.cho_solve(factor, Rb)

    def __call__(self, Xr: np.ndarray, Ur: np.ndarray, W: np.ndarray):
        """(X, U): X (N+1, n) with X_0 = Xr_0 and X_{k+1} = A X_k + B U_k + E W_k, U (N, m).

        Xr (N+1, n), Ur (N, m): the per-stage steady states; W (N, q): w_bar_0..N-1.
        """
        N = self.N
        Xr, Ur, W = (np.asarray(a, dtype=float) for a in (Xr, Ur, W))
        if Xr.shape != (N + 1, self.A.shape[0]) or Ur.shape != (N, self.B.shape[1]):
            raise ValueError(f"Xr must be ({N + 1}, n) and Ur ({N}, m), got {Xr.shape}, {Ur.shape}")
        if W.shape != (N, self.E.shape[1]):
            raise ValueError(f"W must be ({N}, q), got {W.shape}")
        u = self._Ux @ Xr[1:].ravel() + self._U0 @ Xr[0] + self._Uw @ W.ravel()
        u += self._Uu @ Ur.ravel()
        U = u.reshape(Ur.shape)
        X = np.empty_like(Xr)
        X[0] = Xr[0]
        for k in range(N):
            X[k + 1] = self.A @ X[k] + self.B @ U[k] + self.E @ W[k]
        return X, U
