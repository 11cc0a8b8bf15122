"""LC-filter model of one DG in the dq frame, paper eq. (4), and its discretisation.

State x = [v_d, v_q, i_fd, i_fq] (capacitor voltage, inductor current), input
u = [u_d, u_q] (inverter voltage, the paper's V_od, V_oq), measured disturbance
w = i_o = [i_od, i_oq] (output/load current):

    dx/dt = A_c x + B_c u + E_c i_o                                    (eq. 4)

The discrete model x(k+1) = A x(k) + B u(k) + E i_o(k) (eq. ModelDisc without w_2)
is the exact zero-order-hold discretisation: u and i_o held over one period T_s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

STATE_NAMES = ("v_d", "v_q", "i_fd", "i_fq")
INPUT_NAMES = ("u_d", "u_q")
DISTURBANCE_NAMES = ("i_od", "i_oq")


def continuous_matrices(R_f: float, L_f: float, C_f: float, omega: float):
    """Continuous-time (A_c, B_c, E_c) of eq. (4) for filter R_f, L_f, C_f at speed omega."""
    for name, v in (("R_f", R_f), ("L_f", L_f), ("C_f", C_f)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    if not np.isfinite(omega):
        raise ValueError(f"omega must be finite, got {omega!r}")
    A = np.array(
        [
            [0.0, omega, 1.0 / C_f, 0.0],
            [-omega, 0.0, 0.0, 1.0 / C_f],
            [-1.0 / L_f, 0.0, -R_f / L_f, omega],
            [0.0, -1.0 / L_f, -omega, -R_f / L_f],
        ]
    )
    B = np.array([[0.0, 0.0], [0.0, 0.0], [1.0 / L_f, 0.0], [0.0, 1.0 / L_f]])
    E = np.array([[-1.0 / C_f, 0.0], [0.0, -1.0 / C_f], [0.0, 0.0], [0.0, 0.0]])
    return A, B, E


def discretise_zoh(A_c: np.ndarray, B_c: np.ndarray, T: float):
    """Exact ZOH discretisation: returns (Phi, Gamma) = (e^{A_c T}, int_0^T e^{A_c s} ds B_c).

    Computed as one matrix exponential of the block matrix [[A_c, B_c], [0, 0]] T
    (Van Loan), which is exact also when A_c is singular.
    """
    A_c = np.asarray(A_c, dtype=float)
    B_c = np.asarray(B_c, dtype=float)
    n = A_c.shape[0]
    if A_c.shape != (n, n) or B_c.ndim != 2 or B_c.shape[0] != n:
        raise ValueError(f"A_c must be square and B_c have {n} rows; got {A_c.shape}, {B_c.shape}")
    if not (np.isfinite(T) and T >= 0):
        raise ValueError(f"T must be finite and >= 0, got {T!r}")
    m = B_c.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A_c
    M[:n, n:] = B_c
    F = expm(M * T)
    return F[:n, :n], F[:n, n:]


@dataclass(frozen=True)
class DiscreteModel:
    """x(k+1) = A x(k) + B u(k) + E w(k), y = C x; a model for the controllers.

    ``state_names`` labels x; for the delay-augmented model the last two states are
    the previous command u(k-1).
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    T_s: float
    state_names: tuple[str, ...]

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    def step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
        return self.A @ x + self.B @ u + self.E @ w


def plain_model(R_f: float, L_f: float, C_f: float, omega: float, T_s: float) -> DiscreteModel:
    """ZOH model without delay: (A, B, E) of eq. (ModelDisc)."""
    A_c, B_c, E_c = continuous_matrices(R_f, L_f, C_f, omega)
    Phi, G = discretise_zoh(A_c, np.hstack([B_c, E_c]), T_s)
    C = np.hstack([np.eye(2), np.zeros((2, 2))])
    return DiscreteModel(Phi, G[:, :2], G[:, 2:], C, T_s, STATE_NAMES)


def augment_delay(A_c: np.ndarray, B_c: np.ndarray, Phi: np.ndarray, T_s: float, delay: float):
    """(A, B) of z = [x; u(k-1)] for x' = A_c x + B_c u whose command u(k) takes effect at
    k T_s + delay (0 <= delay < T_s); Phi = e^{A_c T_s} as the caller computed it:

        x(k+1) = Phi x(k) + Phi(T_s - delay) Gamma(delay) u(k-1) + Gamma(T_s - delay) u(k)
    """
    if not (0.0 <= delay < T_s):
        raise ValueError(f"delay must satisfy 0 <= delay < T_s, got delay={delay}, T_s={T_s}")
    n, m = B_c.shape
    _, G_delay = discretise_zoh(A_c, B_c, delay)
    Phi_rest, G_rest = discretise_zoh(A_c, B_c, T_s - delay)
    A = np.zeros((n + m, n + m))
    A[:n, :n] = Phi
    A[:n, n:] = Phi_rest @ G_delay
    B = np.zeros((n + m, m))
    B[:n, :] = G_rest
    B[n:, :] = np.eye(m)
    return A, B


def delay_augmented_model(
    R_f: float, L_f: float, C_f: float, omega: float, T_s: float, delay: float
) -> DiscreteModel:
    """Exact discrete model with a computation delay 0 <= delay < T_s.

    The command u(k) computed from the sample at k takes effect at k T_s + delay; before
    that u(k-1) is still applied. With Phi(t) = e^{A_c t} and Gamma(t) = int_0^t e^{A_c s} ds B_c:

        x(k+1) = Phi(T_s) x(k) + Phi(T_s - delay) Gamma(delay) u(k-1)
                 + Gamma(T_s - delay) u(k) + Gamma_E(T_s) i_o(k)

    Augmenting z = [x; u(k-1)] gives an LTI model with 6 states, used by every controller
    so that the delay is compensated exactly rather than ignored.
    """
    A_c, B_c, E_c = continuous_matrices(R_f, L_f, C_f, omega)
    Phi, G_all = discretise_zoh(A_c, np.hstack([B_c, E_c]), T_s)
    G_E = G_all[:, 2:]
    A, B = augment_delay(A_c, B_c, Phi, T_s, delay)
    E = np.zeros((6, 2))
    E[:4, :] = G_E
    C = np.hstack([np.eye(2), np.zeros((2, 4))])
    return DiscreteModel(A, B, E, C, T_s, STATE_NAMES + ("u_prev_d", "u_prev_q"))


def steady_state(model: DiscreteModel, y_ref: np.ndarray, w: np.ndarray):
    """Steady state (x_r, u_r) with C x_r = y_ref under a constant disturbance w.

    Solves x_r = A x_r + B u_r + E w, C x_r = y_ref. For w = 0 and a square full-rank
    system this is Lemma 1's u_r = B^+(r - A r); including the (predicted) load current
    in the balance is what makes the tracking offset-free (paper README item 2).
    """
    y_ref = np.asarray(y_ref, dtype=float).reshape(-1)
    w = np.asarray(w, dtype=float).reshape(-1)
    n, m = model.n, model.m
    p = model.C.shape[0]
    if y_ref.shape != (p,):
        raise ValueError(f"y_ref must have shape ({p},), got {y_ref.shape}")
    if w.shape != (model.E.shape[1],):
        raise ValueError(f"w must have shape ({model.E.shape[1]},), got {w.shape}")
    M = np.block([[np.eye(n) - model.A, -model.B], [model.C, np.zeros((p, m))]])
    rhs = np.concatenate([model.E @ w, y_ref])
    sol = np.linalg.solve(M, rhs)
    return sol[:n], sol[n:]


def steady_state_operator(model: DiscreteModel):
    """Linear maps (Gx_y, Gx_w, Gu_y, Gu_w) with x_r = Gx_y y + Gx_w w, u_r = Gu_y y + Gu_w w.

    Precomputed once so that a controller gets (x_r, u_r) per step by two mat-vecs.
    """
    n, m = model.n, model.m
    p = model.C.shape[0]
    q = model.E.shape[1]
    M = np.block([[np.eye(n) - model.A, -model.B], [model.C, np.zeros((p, m))]])
    Minv = np.linalg.inv(M)
    rhs_w = np.vstack([model.E, np.zeros((p, q))])
    rhs_y = np.vstack([np.zeros((n, p)), np.eye(p)])
    Sw = Minv @ rhs_w
    Sy = Minv @ rhs_y
    return Sy[:n], Sw[:n], Sy[n:], Sw[n:]
