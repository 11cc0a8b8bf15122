"""The robust design of issue 14 (control/robust_design.py, tube/robust_gain.py,
model/loaded_filter.py), checked against independent computations: the ancillary K over
the vertices and a dense interior grid of the box, a common quadratic Lyapunov function
(LMI, cvxpy + Clarabel), P = Lyapunov(K), X_f invariant for A_K, the tube inside X with
the stated margin, the stage weights over the box with loads."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_lyapunov
from scipy.optimize import linprog

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.factory import make_controller
from lrmpc_ros.control.robust_design import (
    box_vertices_rel,
    design_vertices,
    dq_symmetric_gain,
    stage_weight_search,
    true_model,
)
from lrmpc_ros.control.tube_controller import TubeControllerConfig
from lrmpc_ros.model.lc_filter import delay_augmented_model
from lrmpc_ros.model.loaded_filter import loaded_delay_augmented_model, series_rl_load
from lrmpc_ros.tube.robust_gain import tube_support, worst_spectral_radius

P = DGParameters()
BOX = (0.1, 0.2, 0.1)


@pytest.fixture(scope="module")
def rmpc():
    return make_controller("rmpc", P, {})


def _rho(M):
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def test_ancillary_gain_is_dq_symmetric_and_robust_on_vertices_and_a_dense_grid(rmpc):
    K = rmpc.mpc.design.K
    cfg = rmpc.config
    assert np.allclose(K, dq_symmetric_gain(rmpc.ancillary.theta))
    for j in range(3):  # blocks [[a, b], [-b, a]]
        blk = K[:, 2 * j : 2 * j + 2]
        assert blk[0, 0] == blk[1, 1] and blk[0, 1] == -blk[1, 0]
    at_vertices = [_rho(m.A + m.B @ K) for m in (true_model(P, u) for u in box_vertices_rel(BOX))]
    assert max(at_vertices) <= cfg.ancillary_rho_max + 1e-3
    grid = itertools.product(
        np.linspace(-BOX[0], BOX[0], 5),
        np.linspace(-BOX[1], BOX[1], 11),
        np.linspace(-BOX[2], BOX[2], 7),
    )
    inside = [_rho(m.A + m.B @ K) for m in (true_model(P, Uncertainty(*u)) for u in grid)]
    assert max(inside) <= cfg.ancillary_rho_max + 1e-3
    nominal = true_model(P, Uncertainty(0, 0, 0))
    assert _rho(nominal.A + nominal.B @ K) == pytest.approx(rmpc.ancillary.nominal_rho, abs=1e-12)


def test_a_common_quadratic_lyapunov_function_holds_over_the_eight_vertices(rmpc):
    """LMI: P >= I, A_i^T P A_i <= rate^2 P at every vertex (scaled coordinates)."""
    cp = pytest.importorskip("cvxpy")
    K = rmpc.mpc.design.K
    S = np.diag([P.v_peak] * 2 + [P.i_peak] * 2 + [P.v_peak] * 2)
    closed = [
        np.linalg.solve(S, (m.A + m.B @ K) @ S)
        for m in (true_model(P, u) for u in box_vertices_rel(BOX))
    ]

    def feasible(rate):
        X = cp.Variable((6, 6), symmetric=True)
        cons = [X >> np.eye(6)] + [rate**2 * X - M.T @ X @ M >> 0 for M in closed]
        prob = cp.Problem(cp.Minimize(0), cons)
        prob.solve(solver=cp.CLARABEL)
        return prob.status == "optimal"

    assert feasible(0.97)
    assert not feasible(0.9)  # the rate is a real statement: it cannot be beaten by far


def test_terminal_weight_is_the_lyapunov_solution_of_k(rmpc):
    ds = rmpc.mpc.design
    A_K = ds.A + ds.B @ ds.K
    expect = solve_discrete_lyapunov(A_K.T, ds.Q + ds.K.T @ ds.R @ ds.K)
    assert np.allclose(ds.P, expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max())
    residual = ds.Q + ds.K.T @ ds.R @ ds.K + A_K.T @ ds.P @ A_K - ds.P
    assert np.abs(residual).max() <= 1e-8 * np.abs(ds.P).max()


def test_terminal_set_is_invariant_for_a_k(rmpc):
    """max_{D xi <= 1} D_i A_K xi <= 1 for every row (LP, scaled coordinates)."""
    ds = rmpc.mpc.design
    D = ds.terminal.D
    A_K = ds.scaled.A + ds.scaled.B @ ds.scaled.K
    for row in D @ A_K:
        res = linprog(-row, A_ub=D, b_ub=np.ones(D.shape[0]), bounds=[(None, None)] * 6)
        assert res.status == 0 and -res.fun <= 1 + 1e-7


def test_tube_support_is_exact_and_fits_x_with_the_stated_margin(rmpc):
    ds = rmpc.mpc.design
    G0, hw, _ = rmpc.disturbance.directions(ds.E)
    A_K = ds.A + ds.B @ ds.K
    # independent: explicit powers, 600 terms (nominal rho about 0.6: tail below 1e-130)
    expect, power = 0.0, np.eye(6)
    for _ in range(600):
        expect += np.abs(power[0] @ G0) @ hw
        power = A_K @ power
    got = tube_support(A_K, G0, hw, np.eye(6)[0])
    assert got == pytest.approx(expect, rel=1e-8)  # the sum stops at terms of 1e-9
    # the tube of rmpc's design W is the one the search keeps in the room of X
    assert got == pytest.approx(rmpc.ancillary.room_support, rel=1e-12)
    margin_vd = ds.margins()[0][0]  # the parametric mRPI: an outer approximation
    assert got <= margin_vd <= 1.01 * got
    cfg = rmpc.config
    room = cfg.v_max_pu * P.v_peak - (1 + cfg.w2_reference_band_pu) * P.v_peak - margin_vd
    assert room >= 0.05 * P.v_peak  # docs/robustness.md: at least 5 % of v_peak left


def test_loaded_model_reduces_to_the_filter_without_load_and_matches_expm():
    """A load of almost infinite impedance leaves the filter rows of the plain model; the
    load rows follow the continuous R-L equation (checked with one expm)."""
    plain = delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay)
    A, B = loaded_delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay, 1e9, 1.0)
    obs = [0, 1, 2, 3, 6, 7]
    assert np.allclose(A[np.ix_(obs, obs)], plain.A, atol=1e-9)
    assert np.allclose(B[obs], plain.B, atol=1e-12)
    R_l, L_l = series_rl_load(340e3, 0.9, P.V_base, P.omega_0)
    assert np.hypot(R_l, P.omega_0 * L_l) == pytest.approx(P.V_base**2 / 340e3)
    A, _ = loaded_delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay, R_l, L_l)
    A_c = np.array(
        [
            [0, P.omega_0, 1 / P.C_f, 0, -1 / P.C_f, 0],
            [-P.omega_0, 0, 0, 1 / P.C_f, 0, -1 / P.C_f],
            [-1 / P.L_f, 0, -P.R_f / P.L_f, P.omega_0, 0, 0],
            [0, -1 / P.L_f, -P.omega_0, -P.R_f / P.L_f, 0, 0],
            [1 / L_l, 0, 0, 0, -R_l / L_l, P.omega_0],
            [0, 1 / L_l, 0, 0, -P.omega_0, -R_l / L_l],
        ]
    )
    assert np.allclose(A[:6, :6], expm(A_c * P.T_s), rtol=1e-9, atol=1e-9)


def test_shipped_stage_weights_make_the_mpc_law_robust_with_loads_and_old_ones_not(rmpc):
    """The mpc's law (LQR of the stage weights) over the box with the design loads:
    the shipped weights hold (<= 0.97), the first round's (r_u = 1e-4) and the lead's
    zero-load choice (r_u = 100) do not."""
    cfg = TubeControllerConfig()
    rows = stage_weight_search(
        P, BOX, cfg.w2_load_current_pu, rmpc.mpc.design.K, (cfg.q_i,), (1e-4, 100.0, cfg.r_u), 5
    )
    worst = {r["r_u"]: r["mpc"] for r in rows}
    assert worst[cfg.r_u] <= 0.97
    assert worst[1e-4] > 1.0 and worst[100.0] > 1.0
    mpc = make_controller("mpc", P, {})
    loaded = design_vertices(P, BOX, cfg.w2_load_current_pu)
    assert worst_spectral_radius(mpc.mpc.design.K, loaded) == pytest.approx(worst[cfg.r_u])
