"""Steady state (Lemma 1 with a disturbance mean) and the terminal set X_f = theta O."""

import numpy as np
import pytest

from lrmpc_ros.model import delay_augmented_model, steady_state
from lrmpc_ros.tube import (
    Polytope,
    ScaledTerminalSet,
    lqr,
    maximal_invariant_set,
    steady_state_operator,
)


def test_steady_state_operator_matches_model_module_and_balance():
    mdl = delay_augmented_model(1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6)
    Gxr, Gxw, Gur, Guw = steady_state_operator(mdl.A, mdl.B, mdl.E, mdl.C)
    r, w = np.array([489.9, 0.0]), np.array([300.0, -120.0])
    xr, ur = Gxr @ r + Gxw @ w, Gur @ r + Guw @ w
    xr2, ur2 = steady_state(mdl, r, w)
    np.testing.assert_allclose(xr, xr2, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ur, ur2, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(mdl.A @ xr + mdl.B @ ur + mdl.E @ w, xr, atol=1e-9)
    np.testing.assert_allclose(mdl.C @ xr, r, atol=1e-9)
    # Lemma 1's u_r = B^+(r - A r) is the special case with C = I, w = 0 and B invertible
    A, B = np.array([[0.9, 0.2], [0.0, 0.8]]), np.array([[1.0, 0.0], [0.3, 1.0]])
    Gxr, _, Gur, _ = steady_state_operator(A, B, np.zeros((2, 1)), np.eye(2))
    r2 = np.array([1.0, -2.0])
    np.testing.assert_allclose(Gur @ r2, np.linalg.pinv(B) @ (r2 - A @ r2), atol=1e-12)
    with pytest.raises(ValueError, match="full row rank"):
        steady_state_operator(np.eye(2), np.zeros((2, 1)), np.zeros((2, 1)), np.array([[1.0, 0.0]]))


def _sample_polytope(P: Polytope, k, rng, box):
    pts = rng.uniform(-box, box, size=(20 * k, P.dim))
    inside = pts[(pts @ P.F.T <= P.f).all(axis=1)]
    return inside[:k]


def test_maximal_invariant_set_is_invariant_and_maximal():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    res = lqr(A, B, np.eye(2), 0.01 * np.eye(1))
    H = np.vstack([np.eye(2), -np.eye(2), res.K, -res.K])
    b = np.array([5.0, 2.0, 5.0, 2.0, 1.0, 1.0])
    inv, k_star = maximal_invariant_set(res.A_K, H, b)
    rng = np.random.default_rng(0)
    pts = _sample_polytope(inv, 500, rng, 6.0)
    assert len(pts) > 100
    nxt = pts @ res.A_K.T
    assert (nxt @ inv.F.T <= inv.f + 1e-9).all()  # invariance
    assert (pts @ H.T <= b + 1e-9).all()  # admissibility
    # maximality: a point of the constraint set outside O leaves it within k* + 1 steps
    cand = rng.uniform(-6, 6, size=(4000, 2))
    cand = cand[(cand @ H.T <= b).all(axis=1) & ~(cand @ inv.F.T <= inv.f + 1e-12).all(axis=1)]
    for x in cand[:50]:
        viol, z = False, x.copy()
        for _ in range(k_star + 2):
            z = res.A_K @ z
            viol |= bool((H @ z > b + 1e-12).any())
        assert viol


def test_scaled_terminal_set_for_shifted_references():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    res = lqr(A, B, np.eye(2), 0.1 * np.eye(1))
    H = np.vstack([np.eye(2), -np.eye(2), res.K, -res.K])
    T = ScaledTerminalSet(res.A_K, H, np.array([5.0, 2.0, 5.0, 2.0, 1.0, 1.0]))
    rng = np.random.default_rng(1)
    for _ in range(20):
        b = rng.uniform(0.05, 6.0, size=6)  # distances of a shifted steady state to the bounds
        th = T.theta(b)
        assert (th * T.h <= b + 1e-12).all()
        scaled = Polytope(T.D, th * np.ones(T.D.shape[0]))
        pts = _sample_polytope(scaled, 50, rng, 6.0 * max(th, 1e-3))
        for x in pts:  # theta O is invariant and admissible
            z = x.copy()
            for _ in range(30):
                assert (H @ z <= b + 1e-9).all()
                z = res.A_K @ z
    assert T.theta(-np.ones(6)) == 0.0
