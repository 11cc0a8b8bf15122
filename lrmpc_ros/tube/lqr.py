"""Ancillary gain K and terminal weight P (eq. (FeedPol), (Ak), Lemma 1).

Sign convention of the paper, eq. (FeedPol): ``u = u~ + K (x - x~)``, so the error
``e = x - x~`` obeys ``e+ = A_K e + w`` with ``A_K = A + B K`` (eq. (Ak)), which must be
Schur. K is the discrete LQR gain of (A, B, Q, R), from ``scipy.linalg.solve_discrete_are``:

    P = A^T P A - A^T P B (R + B^T P B)^{-1} B^T P A + Q,
    K = -(R + B^T P B)^{-1} B^T P A.

P also satisfies ``P = Q + K^T R K + A_K^T P A_K`` (the Lyapunov equation of the
paper's stability proof), so it is the terminal weight of eq. (Optim): inside the
terminal set the MPC cost-to-go equals the infinite-horizon cost of the terminal law
``u = u_r + K (x - x_r)``. The paper's printed K is never used (README item 4).

Badly scaled models (volts next to amperes) are solved in scaled coordinates
``x = D_x x^``, ``u = D_u u^``; the returned K and P are in the original units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from lrmpc_ros.tube.sets import as_array

__all__ = [
    "LQRResult",
    "check_schur",
    "finite_horizon_gain",
    "lqr",
    "lyapunov_terminal_weight",
    "spectral_radius",
]


@dataclass(frozen=True)
class LQRResult:
    """K (m, n) with u = K x; P (n, n) the DARE solution; A_K = A + B K; rho(A_K)."""

    K: np.ndarray
    P: np.ndarray
    A_K: np.ndarray
    spectral_radius: float


def spectral_radius(M) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))


def check_schur(A_K, name: str = "A_K", margin: float = 1e-9) -> float:
    """Return rho(A_K); raise ValueError unless rho(A_K) < 1 - margin (Schur)."""
    rho = spectral_radius(A_K)
    if not np.isfinite(rho) or rho >= 1.0 - margin:
        raise ValueError(
            f"{name} = A + B K is not Schur (spectral radius {rho:.6g} >= 1); with the "
            "convention u = u~ + K (x - x~) K must stabilise A + B K"
        )
    return rho


def _check_weights(Q, R, n, m):
    Q = as_array(Q, "Q", (n, n))
    R = as_array(R, "R", (m, m))
    if not np.allclose(Q, Q.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(Q).max())):
        raise ValueError("Q must be symmetric")
    if not np.allclose(R, R.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(R).max())):
        raise ValueError("R must be symmetric")
    Q = 0.5 * (Q + Q.T)
    R = 0.5 * (R + R.T)
    if np.linalg.eigvalsh(Q).min() < -1e-10 * max(1.0, np.abs(Q).max()):
        raise ValueError("Q must be positive semidefinite")
    if np.linalg.eigvalsh(R).min() <= 0:
        raise ValueError("R must be positive definite")
    return Q, R


def _scales(scale, dim, name):
    if scale is None:
        return np.ones(dim)
    s = as_array(scale, name, (dim,))
    if (s <= 0).any():
        raise ValueError(f"{name} must be > 0")
    return s


def lqr(A, B, Q, R, state_scale=None, input_scale=None) -> LQRResult:
    """Discrete LQR: K, P of (A, B, Q, R), sign convention u = K x, A + B K Schur.

    ``state_scale`` / ``input_scale`` (positive vectors) only condition the Riccati
    solve; the result is the same LQR gain in the original units.
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"A must be square, got {A.shape}")
    B = as_array(B, "B", (n, None))
    m = B.shape[1]
    Q, R = _check_weights(Q, R, n, m)
    sx = _scales(state_scale, n, "state_scale")
    su = _scales(input_scale, m, "input_scale")
    Ah = A * sx[None, :] / sx[:, None]
    Bh = B * su[None, :] / sx[:, None]
    Qh = Q * np.outer(sx, sx)
    Rh = R * np.outer(su, su)
    try:
        Ph = solve_discrete_are(Ah, Bh, Qh, Rh)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"DARE has no stabilising solution for (A, B, Q, R): {exc}") from None
    Kh = -np.linalg.solve(Rh + Bh.T @ Ph @ Bh, Bh.T @ Ph @ Ah)
    K = Kh * su[:, None] / sx[None, :]
    P = Ph / np.outer(sx, sx)
    P = 0.5 * (P + P.T)
    A_K = A + B @ K
    rho = check_schur(A_K)
    return LQRResult(K=K, P=P, A_K=A_K, spectral_radius=rho)


def lyapunov_terminal_weight(A, B, K, Q, R) -> np.ndarray:
    """P = Q + K^T R K + A_K^T P A_K for a given stabilising K (paper's stability proof).

    Equal to the DARE solution when K is the LQR gain of the same (Q, R); used when
    the ancillary gain has its own weights.
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    m = B.shape[1]
    K = as_array(K, "K", (m, n))
    Q, R = _check_weights(Q, R, n, m)
    A_K = A + B @ K
    check_schur(A_K)
    P = solve_discrete_lyapunov(A_K.T, Q + K.T @ R @ K)
    return 0.5 * (P + P.T)


def finite_horizon_gain(A, B, Q, R, P, N: int) -> np.ndarray:
    """First-stage gain of the unconstrained horizon-N LQ problem with terminal weight P
    (u = K x, Riccati recursion from P): a nominal MPC's law away from its constraints.
    Equal to the LQR gain of (Q, R) when P is their DARE solution."""
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    Q, R = _check_weights(Q, R, n, B.shape[1])
    P = as_array(P, "P", (n, n))
    if not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be an integer >= 1, got {N!r}")
    K = np.zeros((B.shape[1], n))
    for _ in range(int(N)):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A + A.T @ P @ B @ K
        P = 0.5 * (P + P.T)
    return K
