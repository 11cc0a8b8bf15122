"""Ancillary gain K (LQR, u = u~ + K (x - x~)) and terminal weight P."""

import numpy as np
import pytest

from lrmpc_ros.model import delay_augmented_model
from lrmpc_ros.tube import check_schur, lqr, lyapunov_terminal_weight, spectral_radius

A_DI = np.array([[1.0, 1.0], [0.0, 1.0]])
B_DI = np.array([[0.5], [1.0]])


def _riccati_iteration(A, B, Q, R, iters=5000):
    P = Q.copy()
    for _ in range(iters):
        K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A + A.T @ P @ B @ K
    return K, P


def test_double_integrator_gain_matches_riccati_iteration_and_is_schur():
    Q, R = np.eye(2), np.array([[0.01]])
    res = lqr(A_DI, B_DI, Q, R)
    K_it, P_it = _riccati_iteration(A_DI, B_DI, Q, R)
    np.testing.assert_allclose(res.K, K_it, rtol=1e-9)
    np.testing.assert_allclose(res.P, P_it, rtol=1e-9)
    assert res.spectral_radius < 1.0
    assert spectral_radius(A_DI + B_DI @ res.K) == pytest.approx(res.spectral_radius)
    # sign convention: u = K x stabilises, i.e. K has negative entries here
    assert (res.K < 0).all()


def test_P_solves_the_papers_lyapunov_equation():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(6, 6)) * 0.6
    B = rng.normal(size=(6, 2))
    Q, R = np.diag(rng.uniform(0.5, 2, 6)), np.diag([0.3, 0.7])
    res = lqr(A, B, Q, R)
    A_K = A + B @ res.K
    np.testing.assert_allclose(
        res.P, Q + res.K.T @ R @ res.K + A_K.T @ res.P @ A_K, rtol=1e-8, atol=1e-8
    )
    np.testing.assert_allclose(lyapunov_terminal_weight(A, B, res.K, Q, R), res.P, rtol=1e-8)
    assert check_schur(A_K) < 1.0


def test_realistic_delay_model_scaled_solve_is_schur():
    mdl = delay_augmented_model(1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6)
    sx = np.array([490, 490, 300, 300, 490, 490.0])
    Q = np.diag([1, 1, 0.1, 0.1, 0, 0]) / sx**2
    R = 0.1 * np.eye(2) / 490.0**2
    res = lqr(mdl.A, mdl.B, Q, R, state_scale=sx, input_scale=[490, 490])
    unscaled = lqr(mdl.A, mdl.B, Q, R)
    np.testing.assert_allclose(res.K, unscaled.K, rtol=1e-6, atol=1e-12)
    assert res.spectral_radius < 0.9
    # the paper's printed K (README item 4) is not what LQR gives, and is not needed
    printed = np.array([[-2.79e-4, -1.14e-4, 0.0369, 0.018], [-0.0028, 0.0057, 0.018, 0.1141]])
    assert not np.allclose(res.K[:, :4], printed, atol=1e-3)


def test_not_stabilisable_raises():
    with pytest.raises(ValueError):
        lqr(np.diag([1.2, 0.5]), np.array([[0.0], [1.0]]), np.eye(2), np.eye(1))
    with pytest.raises(ValueError, match="not Schur"):
        check_schur(np.diag([1.0, 0.2]))
    with pytest.raises(ValueError, match="R must be positive definite"):
        lqr(A_DI, B_DI, np.eye(2), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="Q"):
        lqr(A_DI, B_DI, np.eye(3), np.eye(1))
