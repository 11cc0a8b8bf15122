"""Outer approximation S of S_K(inf): invariance, error bound, linear re-tightening."""

import numpy as np
import pytest

from lrmpc_ros.model import delay_augmented_model
from lrmpc_ros.tube import BoxDisturbance, ParametricMRPI, Zonotope, lqr, minkowski_sum

A_DI = np.array([[1.0, 1.0], [0.0, 1.0]])
B_DI = np.array([[0.5], [1.0]])


def _delay_case():
    mdl = delay_augmented_model(1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6)
    sx = np.array([490, 490, 300, 300, 490, 490.0])
    res = lqr(
        mdl.A,
        mdl.B,
        np.diag([1, 1, 0.1, 0.1, 0, 0]) / sx**2,
        0.1 * np.eye(2) / 490**2,
        sx,
        [490, 490],
    )
    dist = BoxDisturbance([20.0, 20.0], L2=[5.0, 5.0, 8.0, 8.0, 0.0, 0.0])
    G0, hw, c = dist.directions(mdl.E)
    return mdl, res.A_K, dist, G0, hw, sx


def _invariance_violation(A_K, S: Zonotope, W: Zonotope, D):
    """max_d h_{A_K S (+) W}(d) - h_S(d) over directions D (<= 0 iff invariant on D)."""
    img = minkowski_sum(S.linear_map(A_K), W)
    return np.max(img.support(D) - S.support(D))


def test_double_integrator_S_is_rpi_and_tight():
    res = lqr(A_DI, B_DI, np.eye(2), 0.01 * np.eye(1))
    dist = BoxDisturbance([0.1, 0.1])
    G0, hw, c = dist.directions(np.eye(2))
    mr = ParametricMRPI(res.A_K, G0, hw, c, eps_rel=1e-3)
    S, W = mr.zonotope(hw), dist.zonotope(np.eye(2))
    rng = np.random.default_rng(0)
    D = rng.normal(size=(4000, 2))
    scale = S.support(D)
    assert _invariance_violation(res.A_K, S, W, D) <= 1e-12 * scale.max()
    # the check discriminates: the truncated sum F_s(W) without the tail term is not RPI
    assert _invariance_violation(res.A_K, mr.inner_zonotope(hw, mr.s), W, D) > 1e-6
    # pointwise: vertices and random points of S and W (LP membership)
    E = np.vstack([S.sample(40, rng, vertices=True), S.sample(40, rng)])
    Wp = np.vstack([W.sample(40, rng, vertices=True), W.sample(40, rng)])
    for e, w in zip(E, Wp, strict=True):
        assert S.contains(res.A_K @ e + w, tol=1e-9)
    # outer approximation of S_K(inf), within the reported epsilon
    Finf = minkowski_sum(
        *[Zonotope(np.zeros(2), np.linalg.matrix_power(res.A_K, j) @ W.G) for j in range(200)]
    )
    hs, hf = S.support(D), Finf.support(D)
    assert (hs >= hf - 1e-12).all()
    eps = mr.epsilon(hw)
    assert (hs <= hf + np.abs(D) @ eps + 1e-12).all()
    assert mr.report.epsilon_rel <= 1e-3
    assert 0 < mr.alpha < 1 and mr.s >= 1


def test_non_full_dimensional_W_of_the_delay_model():
    mdl, A_K, dist, G0, hw, sx = _delay_case()
    W = dist.zonotope(mdl.E)
    # W is flat in the u(k-1) coordinates: the classical test A_K^s W in alpha W must fail
    e5 = np.eye(6)[4]
    assert W.support(e5) == 0.0
    for s in (1, 5, 20):
        As = np.linalg.matrix_power(A_K, s)
        assert W.linear_map(As).support(e5) > 0.0  # never inside alpha W for any alpha
    mr = ParametricMRPI(A_K, G0, hw, eps_rel=1e-3, state_scale=sx)
    assert 0 < mr.alpha < 1
    S = mr.zonotope(hw)
    rng = np.random.default_rng(1)
    D = rng.normal(size=(3000, 6)) * (1 / sx)  # directions balanced in the units
    D = np.vstack([D, np.eye(6), -np.eye(6)])
    assert _invariance_violation(A_K, S, W, D) <= 1e-10 * S.support(D).max()
    pts = zip(S.sample(25, rng, vertices=True), W.sample(25, rng, vertices=True), strict=True)
    for e, w in pts:
        assert S.contains(A_K @ e + w, tol=1e-7)
    # S_K(inf) is covered (large truncation from inside) and the excess is below epsilon
    Finf = minkowski_sum(*[W.linear_map(np.linalg.matrix_power(A_K, j)) for j in range(120)])
    hs, hf = S.support(D), Finf.support(D)
    assert (hs >= hf - 1e-9).all()
    assert (hs <= hf + np.abs(D) @ mr.epsilon(hw) + 1e-9).all()


def test_bound_valid_for_every_halfwidth_with_the_same_s_alpha():
    mdl, A_K, dist, G0, hw_ref, sx = _delay_case()
    mr = ParametricMRPI(A_K, G0, hw_ref, eps_rel=1e-2, state_scale=sx)
    rng = np.random.default_rng(2)
    D = np.vstack([rng.normal(size=(1500, 6)) / sx, np.eye(6)])
    for _ in range(6):
        hw = hw_ref.copy()
        hw[:2] = (
            rng.uniform(0.0, 5.0, 2) * hw_ref[:2] * rng.choice([0.0, 1.0], 2)
        )  # also 0 and very unequal
        S = mr.zonotope(hw)
        W = Zonotope(np.zeros(6), G0 * hw[None, :])
        assert _invariance_violation(A_K, S, W, D) <= 1e-10 * max(S.support(D).max(), 1.0)


def test_retightening_matrix_equals_support_from_scratch():
    mdl, A_K, dist, G0, hw_ref, sx = _delay_case()
    mr = ParametricMRPI(A_K, G0, hw_ref, eps_rel=1e-3, state_scale=sx)
    rng = np.random.default_rng(3)
    F = rng.normal(size=(12, 6))  # arbitrary constraint rows
    shift, M = mr.support_matrix(F)
    s, m, alpha_m, v = mr.report.s, mr.report.m, mr.report.alpha_m, mr.report.weights
    As = np.linalg.matrix_power(A_K, s)
    r_s = np.max(np.abs(As @ G0) / v[:, None], axis=0)
    assert alpha_m == pytest.approx(np.max(np.abs(np.linalg.matrix_power(A_K, m)) @ v / v))
    for _ in range(5):
        hw = hw_ref.copy()
        hw[:2] = rng.uniform(0.1, 40.0, 2)
        # from scratch: A^j E diag(h1), A^j diag(L2) (j < s), tail beta A^j diag(v) (j < m)
        beta = (r_s @ hw) / (1 - alpha_m)
        gens = [np.linalg.matrix_power(A_K, j) @ mdl.E * hw[:2] for j in range(s)]
        gens += [np.linalg.matrix_power(A_K, j) * hw[2:] for j in range(s)]
        gens += [beta * np.linalg.matrix_power(A_K, j) * v for j in range(m)]
        Z = Zonotope(np.zeros(6), np.hstack(gens))
        np.testing.assert_allclose(shift + M @ hw, Z.support(F), rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(M @ hw, Z.support(-F), rtol=1e-11, atol=1e-9)  # symmetric


def test_centred_and_shifted_W():
    res = lqr(A_DI, B_DI, np.eye(2), 0.01 * np.eye(1))
    dist = BoxDisturbance([0.1, 0.05], w1_centre=[0.02, -0.01])
    G0, hw, c = dist.directions(np.eye(2))
    mr = ParametricMRPI(res.A_K, G0, hw, c)
    np.testing.assert_allclose(mr.c_S, np.linalg.solve(np.eye(2) - res.A_K, c))
    S, W = mr.zonotope(hw), dist.zonotope(np.eye(2))
    D = np.random.default_rng(4).normal(size=(2000, 2))
    assert _invariance_violation(res.A_K, S, W, D) <= 1e-12


def test_inner_sets_are_inside_S_and_validation():
    mdl, A_K, dist, G0, hw, sx = _delay_case()
    mr = ParametricMRPI(A_K, G0, hw, state_scale=sx)
    D = np.random.default_rng(5).normal(size=(500, 6))
    S = mr.zonotope(hw)
    for k in (1, 3, mr.s):
        assert (mr.inner_zonotope(hw, k).support(D) <= S.support(D) + 1e-9).all()
    with pytest.raises(ValueError, match="not Schur"):
        ParametricMRPI(np.diag([1.0, 0.5]), np.eye(2), [1.0, 1.0])
    with pytest.raises(ValueError, match="hw_ref"):
        ParametricMRPI(0.5 * np.eye(2), np.eye(2), [1.0, -1.0])
    with pytest.raises(ValueError, match="half-widths"):
        mr.zonotope(-hw)
