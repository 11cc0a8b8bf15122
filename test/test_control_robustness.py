"""The controllers' linear laws against true plants of the uncertainty box
(lrmpc_ros.control.robustness), checked against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.factory import make_controller
from lrmpc_ros.control.robust_design import box_vertices_rel, true_model
from lrmpc_ros.control.robustness import (
    closed_loop_matrix,
    design_box_warning,
    spectral_radius_at,
)
from lrmpc_ros.control.tube_controller import TubeControllerConfig
from lrmpc_ros.tube.lqr import finite_horizon_gain

P = DGParameters()


def test_vertices_are_the_eight_sign_combinations():
    v = box_vertices_rel((0.1, 0.2, 0.1))
    got = {(u.dR_rel, u.dL_rel, u.dC_rel) for u in v}
    assert len(got) == 8
    assert got == {(a, b, c) for a in (-0.1, 0.1) for b in (-0.2, 0.2) for c in (-0.1, 0.1)}


def test_finite_horizon_gain_from_the_dare_solution_is_the_lqr_gain():
    m = true_model(P, Uncertainty(0, 0, 0))
    S = np.diag([P.v_peak] * 2 + [P.i_peak] * 2 + [P.v_peak] * 2)
    A = np.linalg.solve(S, m.A @ S)
    B = np.linalg.solve(S, m.B * P.v_peak)
    Q, R = np.eye(6), np.eye(2) * 0.1
    X = solve_discrete_are(A, B, Q, R)
    K_lqr = -np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)
    assert np.allclose(finite_horizon_gain(A, B, Q, R, X, 5), K_lqr, atol=1e-9)


def test_tube_controller_closed_loop_is_a_plus_b_k_of_the_true_plant():
    ctrl = make_controller("rmpc", P, {})
    unc = Uncertainty(-0.1, -0.2, -0.1)
    m = true_model(P, unc)
    M = closed_loop_matrix(ctrl, m.A, m.B)
    ev = np.linalg.eigvals(m.A + m.B @ ctrl.mpc.K)
    assert spectral_radius_at(ctrl, P, unc) == pytest.approx(np.max(np.abs(ev)), rel=1e-12)
    assert np.allclose(M, m.A + m.B @ ctrl.mpc.K)


def test_pi_closed_loop_predicts_a_simulated_step():
    """One PI step plus one true-plant step from a random state equals M s."""
    ctrl = make_controller("pi", P, {})
    unc = Uncertainty(0.1, 0.2, 0.1)
    m = true_model(P, unc)
    M = closed_loop_matrix(ctrl, m.A, m.B)
    rng = np.random.default_rng(2)
    s = rng.normal(0, 1.0, 10)
    ctrl.reset()
    ctrl._u_prev, ctrl._int_v, ctrl._int_i = s[4:6].copy(), s[6:8].copy(), s[8:10].copy()
    out = ctrl.make_step(ControllerInput(0, 0.0, s[:4], np.zeros(2), np.zeros(2)))
    z1 = m.A @ s[:6] + m.B @ out.u
    expect = np.concatenate([z1, ctrl._int_v, ctrl._int_i])
    assert np.allclose(M @ s, expect, rtol=1e-9, atol=1e-9)


def test_design_box_warning_names_the_box():
    cfg = TubeControllerConfig()
    for u in box_vertices_rel((0.1, 0.2, 0.1)) + [Uncertainty(0, 0, 0)]:
        assert design_box_warning(u, cfg) is None
    msg = design_box_warning(Uncertainty(0.0, -0.3, 0.0), cfg)
    assert msg is not None and "|dL| <= 0.2" in msg and "-0.3" in msg
