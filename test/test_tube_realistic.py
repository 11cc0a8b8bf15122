"""The realistic 6-state case: LC filter with the 202 us delay (volts next to amperes)."""

import itertools

import numpy as np
import pytest

from lrmpc_ros.model import delay_augmented_model, steady_state
from lrmpc_ros.tube import (
    Box,
    BoxDisturbance,
    Constraints,
    StepStatus,
    TubeMPC,
    TubeMPCOptions,
    parametric_bound,
)

RF, LF, CF, OMEGA, TS, DELAY = 1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6
NOM = delay_augmented_model(RF, LF, CF, OMEGA, TS, DELAY)
UMAX = 2000.0 / np.sqrt(3.0)
X_SET = Box([-650, -650, -1500, -1500, -UMAX, -UMAX], [650, 650, 1500, 1500, UMAX, UMAX])
U_SET = Box([-UMAX, -UMAX], [UMAX, UMAX])
SX = np.array([490, 490, 300, 300, 490, 490.0])
Q = np.diag([1, 1, 0.1, 0.1, 0, 0]) / SX**2
R = 0.1 * np.eye(2) / 490.0**2
VREF = np.array([489.9, 0.0])
IO = np.array([300.0, -100.0])
# operating region over which the parametric error w_2 is bounded (x, u, i_o boxes)
X_OP = Box([400, -100, 0, -400, 350, -150], [580, 100, 700, 300, 650, 150])
U_OP = Box([350, -150], [650, 150])
W_OP = Box([200, -200], [400, 0])
DREL = 0.01  # +-1 % on R_f, L_f, C_f (see docs/tube.md)


def _vertex_models():
    return [
        delay_augmented_model(RF * (1 + a), LF * (1 + b), CF * (1 + c), OMEGA, TS, DELAY)
        for a, b, c in itertools.product((-DREL, DREL), repeat=3)
    ]


@pytest.fixture(scope="module")
def setup():
    models = _vertex_models()
    L2 = 1.05 * parametric_bound(NOM.A, NOM.B, NOM.E, models, X_OP, U_OP, W_OP)
    ctrl = TubeMPC(
        NOM, Constraints(X_SET, U_SET), BoxDisturbance([20.0, 20.0], L2=L2), N=5, Q=Q, R=R
    )
    return ctrl, models, L2


def test_design_numbers(setup):
    ctrl, _, L2 = setup
    assert (L2[4:] == 0).all() and (L2[:4] > 10).all() and (L2[:4] < 20).all()
    rep = ctrl.mrpi.report
    rho = np.max(np.abs(np.linalg.eigvals(ctrl.A_K)))
    assert rho < 0.7 and ctrl.design.spectral_radius == pytest.approx(rho, rel=1e-12)
    assert 10 <= rep.s <= 40 and 0 < rep.alpha < 1e-2
    assert rep.epsilon_rel <= 1e-3
    # tube cross-section: about +-100 V on the voltages, +-170 A on the currents
    hull = ctrl.mrpi.zonotope(ctrl.design.hw_ref).interval_hull().hi
    assert 80 < hull[0] < 120 and 140 < hull[2] < 200
    Xb, Ub = ctrl.tightened_sets()
    assert Xb.contains(steady_state(NOM, VREF, IO)[0])
    assert ctrl.qp_size[0] == 6 * 6 + 2 * 5 + ctrl.qp.n_aux


def test_closed_loop_with_true_perturbed_plants(setup):
    ctrl, models, L2 = setup
    rng = np.random.default_rng(0)
    viol = fallbacks = w2_out = op_out = 0
    for truth in (models[0], models[5], models[7]):
        x = steady_state(truth, VREF, IO)[0]
        start = ctrl.fallback_count
        for _ in range(500):
            res = ctrl.make_step(x, VREF, IO)
            assert np.isfinite(res.u).all()
            w = IO + rng.choice([-20.0, 20.0], 2) * rng.uniform(0.5, 1.0, 2)
            x_next = truth.A @ x + truth.B @ res.u + truth.E @ w
            w2 = x_next - (NOM.A @ x + NOM.B @ res.u + NOM.E @ w)
            w2_out += int((np.abs(w2) > L2 + 1e-9).any())
            op_out += int(not (X_OP.contains(x) and U_OP.contains(res.u)))
            viol += int(not (X_SET.contains(x_next) and U_SET.contains(res.u)))
            x = x_next
        fallbacks += ctrl.fallback_count - start
    assert w2_out == 0 and op_out == 0  # the disturbance really was inside W
    assert viol == 0
    assert fallbacks == 0


def test_offset_free_tracking_under_constant_load():
    ctrl = TubeMPC(
        NOM, Constraints(X_SET, U_SET), BoxDisturbance([20.0, 20.0], L2=5.0), N=5, Q=Q, R=R
    )
    paper = TubeMPC(
        NOM,
        Constraints(X_SET, U_SET),
        BoxDisturbance([20.0, 20.0], L2=5.0),
        N=5,
        Q=Q,
        R=R,
        options=TubeMPCOptions(cost="paper"),
    )
    for c, bound in ((ctrl, 1e-3), (paper, None)):
        x = steady_state(NOM, VREF, np.zeros(2))[0]  # no load, then a 300 - j100 A load
        for _ in range(300):
            res = c.make_step(x, VREF, IO)  # measured load current as feed-forward
            x = NOM.A @ x + NOM.B @ res.u + NOM.E @ IO
        err = np.abs(x[:2] - VREF).max()
        if bound is not None:
            assert err < bound  # offset-free (README item 2)
            assert c.status_counts["optimal"] == 300
        else:
            assert err > 1.0  # the literal ||u~||_R cost: offset


def test_nominal_mpc_variant_and_fallback_on_the_realistic_model():
    x = steady_state(NOM, VREF, IO)[0] + np.array([5.0, -3.0, 20.0, 0.0, 0.0, 0.0])
    # inside the terminal set the MPC is the LQR law (P from the DARE): to 20 mV with the
    # default eps = 1e-5 (scaled units: 1e-5 of ~500 V, a few mV), to 0.1 mV with 1e-8
    for eps, tol in ((1e-5, 2e-2), (1e-8, 1e-4)):
        mpc = TubeMPC(
            NOM,
            Constraints(X_SET, U_SET),
            None,
            N=5,
            Q=Q,
            R=R,
            options=TubeMPCOptions(tube=False, eps_abs=eps, eps_rel=eps, max_iter_cold=100000),
        )
        res = mpc.make_step(x, VREF, IO)
        xr, ur = mpc.steady_state(VREF, IO)
        assert res.status == StepStatus.OPTIMAL
        np.testing.assert_allclose(res.u, ur + mpc.K @ (x - xr), atol=tol)
    assert res.margins_x.max() == 0.0
    mpc.force_failure("infeasible")
    res2 = mpc.make_step(x, VREF, IO)
    assert res2.status == StepStatus.CANDIDATE and np.isfinite(res2.u).all()
