"""The PI baseline: its settings, its bumpless start, and its linear law over the
uncertainty box (lrmpc_ros.control.pi_design) checked against the controller's own
make_step on the plants of lrmpc_ros.model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.pi import PIConfig, PIController
from lrmpc_ros.control.pi_design import (
    DESIGN_NETWORKS,
    box_plants,
    box_spectral_radii,
    harmonic_impedance,
    loaded_closed_loop,
    network_closed_loop,
    network_plant,
    pi_law,
)
from lrmpc_ros.control.robust_design import DESIGN_LOAD_FRACTIONS, DESIGN_LOAD_PF, true_model
from lrmpc_ros.model.lc_filter import continuous_matrices, steady_state
from lrmpc_ros.model.loaded_filter import loaded_delay_augmented_model, series_rl_load

P = DGParameters()
ZERO = np.zeros(2)


def _set_state(ctrl: PIController, c, u_prev) -> None:
    ctrl.reset()
    ctrl._int_v, ctrl._int_i, ctrl._i_ff = c[:2].copy(), c[2:4].copy(), c[4:6].copy()
    ctrl._u_prev = np.asarray(u_prev, dtype=float).copy()


def _controller_state(ctrl: PIController) -> np.ndarray:
    return np.concatenate([ctrl._int_v, ctrl._int_i, ctrl._i_ff])


def _probed_loaded_loop(ctrl: PIController, A_s, B_s) -> np.ndarray:
    """The closed loop [s; c] built column by column from make_step and one plant step."""
    M = np.zeros((14, 14))
    for j in range(14):
        e = np.zeros(14)
        e[j] = 1.0
        s, c = e[:8], e[8:]
        _set_state(ctrl, c, s[6:8])
        u = ctrl.make_step(ControllerInput(0, 0.0, s[:4], s[4:6], ZERO)).u
        M[:8, j] = A_s @ s + B_s @ u
        M[8:, j] = _controller_state(ctrl)
    return M


def _loaded_plant(unc, R_l, L_l):
    t = unc.apply(P)
    return loaded_delay_augmented_model(t.R_f, t.L_f, t.C_f, t.omega_0, t.T_s, t.delay, R_l, L_l)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("f_current_hz", 0.0, "pi.f_current_hz must be > 0"),
        ("integral_ratio_voltage", -1.0, "pi.integral_ratio_voltage must be > 0"),
        ("load_feedforward_hz", -5.0, "pi.load_feedforward_hz must be >= 0"),
        ("voltage_feedforward_gain", 1.5, "pi.voltage_feedforward_gain must be in"),
        ("voltage_feedforward_gain", -0.1, "pi.voltage_feedforward_gain must be >= 0"),
        ("active_damping_ohm", math.nan, "pi.active_damping_ohm must be finite"),
        ("current_limit_a", -1.0, "pi.current_limit_a must be >= 0"),
    ],
)
def test_config_rejects_bad_values_naming_the_key(key, value, match):
    with pytest.raises(ValueError, match=match):
        PIConfig(**{key: value})


def test_config_rejects_unknown_keys_and_accepts_a_negative_damping():
    with pytest.raises(ValueError, match="unknown pi parameter"):
        PIConfig.from_dict({"kp": 1.0})
    assert PIConfig.from_dict({"active_damping_ohm": -0.2}).active_damping_ohm == -0.2


def test_first_command_is_the_steady_state_input_of_the_measured_state():
    """Bumpless start: at the no-load steady state of the reference the first command is
    the steady-state input u_r of eq. (4) (v + R_f i_f + j omega L_f i_f)."""
    from lrmpc_ros.model.lc_filter import delay_augmented_model

    m = delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay)
    r = np.array([P.v_peak, 0.0])
    x_r, u_r = steady_state(m, r, ZERO)
    ctrl = PIController(P)
    u = ctrl.make_step(ControllerInput(0, 0.0, x_r[:4], ZERO, r)).u
    assert np.allclose(u, u_r, atol=1e-6)
    # and it holds there: the next command moves by less than a millivolt
    u2 = ctrl.make_step(ControllerInput(1, P.T_s, x_r[:4], ZERO, r)).u
    assert np.allclose(u2, u_r, atol=1e-3)


def test_the_law_written_out_equals_the_controller_on_random_inputs():
    ctrl = PIController(P)
    law = pi_law(ctrl)
    rng = np.random.default_rng(4)
    for _ in range(5):
        c, y = rng.normal(0, 50.0, 6), rng.normal(0, 50.0, 8)
        _set_state(ctrl, c, y[6:8])
        u = ctrl.make_step(ControllerInput(0, 0.0, y[:4], y[4:6], ZERO)).u
        assert np.allclose(u, law.C_c @ c + law.D_c @ y, rtol=1e-12, atol=1e-9)
        assert np.allclose(_controller_state(ctrl), law.A_c @ c + law.B_c @ y, atol=1e-9)


def test_loaded_closed_loop_is_stable_over_the_box_probed_from_make_step():
    """Shipped PI, nominal plant and the 8 vertices, each with every design load: the loop
    probed from make_step equals the analytic matrix and its spectral radius is < 1."""
    ctrl = PIController(P)
    law = pi_law(ctrl)
    worst = 0.0
    for unc in box_plants():
        for frac in DESIGN_LOAD_FRACTIONS:
            for pf in DESIGN_LOAD_PF:
                R_l, L_l = series_rl_load(frac * 0.35 * P.S_base, pf, P.V_base, P.omega_0)
                A_s, B_s = _loaded_plant(unc, R_l, L_l)
                M = _probed_loaded_loop(ctrl, A_s, B_s)
                assert np.allclose(M, loaded_closed_loop(law, A_s, B_s), atol=1e-9)
                worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(M)))))
    assert worst < 0.99


def test_unloaded_spectral_radius_is_below_one_and_agrees_with_the_robustness_probe():
    from lrmpc_ros.control.robustness import spectral_radius_at

    ctrl = PIController(P)
    for r in box_spectral_radii(ctrl, box_plants()):
        assert r.unloaded < 0.98 and r.loaded < 0.99 and r.network < 0.995
        # the 10-state probe of control/robustness.py misses only the feed-forward
        # filter's own pole (unexcited without load)
        assert spectral_radius_at(ctrl, P, r.plant) == pytest.approx(r.unloaded, abs=1e-9)


def _probed_network_loop(ctrl: PIController, A_n, B_n, Y_n) -> np.ndarray:
    M = np.zeros((16, 16))
    for j in range(16):
        e = np.zeros(16)
        e[j] = 1.0
        s, c = e[:10], e[10:]
        y = Y_n @ s
        _set_state(ctrl, c, y[6:8])
        u = ctrl.make_step(ControllerInput(0, 0.0, y[:4], y[4:6], ZERO)).u
        M[:10, j] = A_n @ s + B_n @ u
        M[10:, j] = _controller_state(ctrl)
    return M


def test_network_loop_probed_from_make_step_is_stable_and_the_old_pi_was_not():
    """Behind the design networks (line into a bus capacitor) at every plant of the box:
    the loop probed from make_step equals the analytic one, radius < 1. The PI shipped
    before (1.5 kHz / 450 Hz, ratios 10 / 4, full feed-forwards, no damping) has a radius
    > 1 behind the two-dg-droop network, at 533 Hz (dq); that run diverged within 45 ms,
    its voltage growing at 515 to 545 Hz first."""
    k2 = P.transformer_ratio**2
    ctrl = PIController(P)
    old = PIController(
        P,
        PIConfig(
            f_current_hz=1500.0,
            f_voltage_hz=450.0,
            integral_ratio_current=10.0,
            integral_ratio_voltage=4.0,
            active_damping_ohm=0.0,
            load_feedforward_hz=0.0,
            voltage_feedforward_gain=1.0,
        ),
    )
    worst = 0.0
    for unc in box_plants():
        t = unc.apply(P)
        for R, X, Q in DESIGN_NETWORKS:
            plant = network_plant(t, R * k2, X * k2 / P.omega_0, Q / (P.omega_0 * P.V_base**2))
            M = _probed_network_loop(ctrl, *plant)
            assert np.allclose(M, network_closed_loop(pi_law(ctrl), *plant), atol=1e-9)
            worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(M)))))
    assert worst < 1.0
    t = Uncertainty(0.1, 0.2, 0.1).apply(P)
    two_dg = network_plant(t, 0.35 * k2, 1.16 * k2 / P.omega_0, 5e3 / (P.omega_0 * 600.0**2))
    ev = np.linalg.eigvals(_probed_network_loop(old, *two_dg))
    k = np.argmax(np.abs(ev))
    assert abs(ev[k]) > 1.0
    assert 500.0 < abs(np.angle(ev[k])) / (2 * math.pi * P.T_s) < 560.0


def test_loaded_loop_decays_in_a_simulation_from_make_step():
    """100 ms of make_step on the heaviest pf 0.8 design load at -10/-20/-10 % from a
    random start: the state decays (analytic radius < 1)."""
    ctrl = PIController(P)
    unc = Uncertainty(-0.1, -0.2, -0.1)
    R_l, L_l = series_rl_load(0.35 * P.S_base, 0.8, P.V_base, P.omega_0)
    A_s, B_s = _loaded_plant(unc, R_l, L_l)
    rho = max(abs(np.linalg.eigvals(loaded_closed_loop(pi_law(ctrl), A_s, B_s))))
    rng = np.random.default_rng(7)
    s, c = rng.normal(0, 10.0, 8), rng.normal(0, 10.0, 6)
    _set_state(ctrl, c, s[6:8])
    n0 = np.linalg.norm(np.concatenate([s, c]))
    for k in range(400):
        u = ctrl.make_step(ControllerInput(k, 0.0, s[:4], s[4:6], ZERO)).u
        s = A_s @ s + B_s @ u
    n1 = np.linalg.norm(np.concatenate([s, _controller_state(ctrl)]))
    assert rho < 1.0 and n1 < 0.1 * n0


def test_harmonic_impedance_matches_a_fine_simulation_with_the_controller():
    """A 30 A current rotating at 6 f_0 drawn at the capacitor of the +10/+20/+10 % filter
    with the 340 kVA pf 0.9 load: the steady-state voltage amplitude from make_step and a
    fine (125 sub-steps per period) integration of the continuous plant equals
    harmonic_impedance x 30 A within 1 %."""
    true = Uncertainty(0.1, 0.2, 0.1).apply(P)
    R_l, L_l = series_rl_load(340e3, 0.9, P.V_base, P.omega_0)
    ctrl = PIController(P)
    f = 6 * P.f_0
    z_expected = harmonic_impedance(pi_law(ctrl), true, (R_l, L_l), f)
    A_f, B_f, E_f = continuous_matrices(true.R_f, true.L_f, true.C_f, true.omega_0)
    A_c = np.zeros((6, 6))
    A_c[:4, :4], A_c[:4, 4:] = A_f, E_f
    A_c[4:, :2] = np.eye(2) / L_l
    A_c[4:, 4:] = [[-R_l / L_l, true.omega_0], [-true.omega_0, -R_l / L_l]]
    n_sub = 125  # 2 us: the 202 us delay is 101 sub-steps
    h = true.T_s / n_sub
    Phi = expm(A_c * h)
    x = np.zeros(6)
    ctrl.reset()
    ctrl._u_prev = ZERO.copy()  # start in the linear regime
    u_prev = ZERO.copy()
    amp = []
    for k in range(1200):
        t_k = k * true.T_s
        i_h = 30.0 * np.array([math.cos(2 * math.pi * f * t_k), math.sin(2 * math.pi * f * t_k)])
        u = ctrl.make_step(ControllerInput(k, t_k, x[:4], x[4:] + i_h, ZERO)).u
        for j in range(n_sub):
            t = t_k + (j + 0.5) * h
            u_act = u_prev if j < round(true.delay / h) else u
            i_now = 30.0 * np.array([math.cos(2 * math.pi * f * t), math.sin(2 * math.pi * f * t)])
            drive = np.concatenate([B_f @ u_act + E_f @ i_now, ZERO])
            x = Phi @ x + np.linalg.solve(A_c, (Phi - np.eye(6)) @ drive)
        u_prev = u
        if k >= 800:
            amp.append(math.hypot(x[0], x[1]))
    assert np.mean(amp) / 30.0 == pytest.approx(z_expected, rel=0.01)


def test_the_unloaded_loop_of_the_robustness_module_is_the_analytic_one():
    """control/robustness.py's probe and pi_design's matrix: the same eigenvalues up to
    the unexcited feed-forward pole."""
    from lrmpc_ros.control.pi_design import unloaded_closed_loop
    from lrmpc_ros.control.robustness import pi_closed_loop

    ctrl = PIController(P)
    m = true_model(P, Uncertainty(0.1, -0.2, 0.1))
    ev_probe = np.sort_complex(np.linalg.eigvals(pi_closed_loop(ctrl, m.A, m.B)))
    ev_law = np.linalg.eigvals(unloaded_closed_loop(pi_law(ctrl), m.A, m.B))
    for ev in ev_probe:
        assert np.min(np.abs(ev_law - ev)) < 1e-7
