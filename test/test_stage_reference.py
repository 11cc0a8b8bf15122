"""TrajectoryReference against an independent solve of the same fit, and its invariants."""

import numpy as np
import pytest

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.model.lc_filter import delay_augmented_model
from lrmpc_ros.tube.stage_reference import TrajectoryReference


def _model():
    p = DGParameters()
    m = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
    return m.A, m.B, m.E


def _kkt_reference(A, B, E, Q, R, N, rho, Xr, Ur, W):
    """The fit as one equality-constrained least squares over z = [x_0..x_N, u_0..u_N-1],
    x_0 = Xr_0 and the dynamics as constraints, solved by its KKT system."""
    n, m = B.shape
    nz = (N + 1) * n + N * m
    xi = lambda k: slice(k * n, (k + 1) * n)  # noqa: E731
    ui = lambda k: slice((N + 1) * n + k * m, (N + 1) * n + (k + 1) * m)  # noqa: E731
    H = np.zeros((nz, nz))
    g = np.zeros(nz)
    for k in range(1, N + 1):
        H[xi(k), xi(k)] += Q
        g[xi(k)] += Q @ Xr[k]
    for k in range(N):
        H[ui(k), ui(k)] += rho * R
        g[ui(k)] += rho * R @ Ur[k]
    rows = []
    rhs = []
    first = np.zeros((n, nz))
    first[:, xi(0)] = np.eye(n)
    rows.append(first)
    rhs.append(Xr[0])
    for k in range(N):
        c = np.zeros((n, nz))
        c[:, xi(k + 1)] = np.eye(n)
        c[:, xi(k)] = -A
        c[:, ui(k)] = -B
        rows.append(c)
        rhs.append(E @ W[k])
    C = np.vstack(rows)
    kkt = np.block([[H, C.T], [C, np.zeros((C.shape[0], C.shape[0]))]])
    sol = np.linalg.lstsq(kkt, np.concatenate([g, np.concatenate(rhs)]), rcond=None)[0]
    z = sol[:nz]
    return z[: (N + 1) * n].reshape(N + 1, n), z[(N + 1) * n :].reshape(N, m)


@pytest.fixture
def case():
    A, B, E = _model()
    n, m = B.shape
    Q = np.diag([1.0, 1.0, 0.1, 0.1, 0.0, 0.0])[:n, :n]
    R = 400.0 * np.eye(m)
    rng = np.random.default_rng(3)
    N = 5
    Xr = rng.normal(size=(N + 1, n)) * 50
    Ur = rng.normal(size=(N, m)) * 50
    W = rng.normal(size=(N, E.shape[1])) * 30
    return A, B, E, Q, R, N, Xr, Ur, W


@pytest.mark.parametrize("rho", [1e-3, 1e-1, 10.0])
def test_matches_an_independent_kkt_solve(case, rho):
    A, B, E, Q, R, N, Xr, Ur, W = case
    X, U = TrajectoryReference(A, B, E, Q, R, N, rho)(Xr, Ur, W)
    Xk, Uk = _kkt_reference(A, B, E, Q, R, N, rho, Xr, Ur, W)
    assert np.allclose(U, Uk, rtol=1e-7, atol=1e-7 * np.abs(Uk).max())
    assert np.allclose(X, Xk, rtol=1e-7, atol=1e-7 * np.abs(Xk).max())


def test_is_a_trajectory_of_the_model(case):
    A, B, E, Q, R, N, Xr, Ur, W = case
    X, U = TrajectoryReference(A, B, E, Q, R, N, 1e-3)(Xr, Ur, W)
    assert np.array_equal(X[0], Xr[0])
    for k in range(N):
        assert np.allclose(X[k + 1], A @ X[k] + B @ U[k] + E @ W[k], atol=1e-9)


def test_a_constant_disturbance_keeps_the_steady_states():
    """For a constant w_bar the steady state (x_r, u_r) is a trajectory: returned as is."""
    A, B, E = _model()
    n, m = B.shape
    N = 5
    w = np.array([120.0, -35.0])
    u_r = np.array([480.0, 60.0])
    # x_r = A x_r + B u_r + E w
    x_r = np.linalg.solve(np.eye(n) - A, B @ u_r + E @ w)
    Xr, Ur, W = np.tile(x_r, (N + 1, 1)), np.tile(u_r, (N, 1)), np.tile(w, (N, 1))
    Q = np.diag([1.0, 1.0, 0.1, 0.1, 0.0, 0.0])
    X, U = TrajectoryReference(A, B, E, Q, 400 * np.eye(m), N, 1e-3)(Xr, Ur, W)
    assert np.allclose(U, Ur, atol=1e-8 * np.abs(u_r).max())
    assert np.allclose(X, Xr, atol=1e-8 * np.abs(x_r).max())


def test_a_large_input_weight_tends_to_the_steady_inputs(case):
    A, B, E, Q, R, N, Xr, Ur, W = case
    _, U = TrajectoryReference(A, B, E, Q, R, N, 1e8)(Xr, Ur, W)
    assert np.allclose(U, Ur, atol=1e-4 * np.abs(Ur).max())


@pytest.mark.parametrize(
    "kwargs, match",
    [({"rho": 0.0}, "rho"), ({"rho": np.nan}, "rho"), ({"N": 0}, "N"), ({"N": 2.5}, "N")],
)
def test_bad_arguments_are_named(kwargs, match):
    A, B, E = _model()
    args = {"Q": np.eye(6), "R": np.eye(2), "N": 5, "rho": 1e-3} | kwargs
    with pytest.raises(ValueError, match=match):
        TrajectoryReference(A, B, E, **args)


def test_bad_shapes_are_named(case):
    A, B, E, Q, R, N, Xr, Ur, W = case
    ref = TrajectoryReference(A, B, E, Q, R, N, 1e-3)
    with pytest.raises(ValueError, match="W must be"):
        ref(Xr, Ur, W[:-1])
    with pytest.raises(ValueError, match="Xr must be"):
        ref(Xr[:-1], Ur, W)
