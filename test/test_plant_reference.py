"""The dq plant against an independent abc simulation of the same circuit (eq. (1) + loads).

The reference (test/reference/abc_reference.py) integrates the phase quantities with
DOP853 at rtol 1e-10 from the scenario's ratings alone; the simulator's abc waveforms are
compared sample by sample on the 40 kHz grid.

Measured agreement (max |v_abc error| / v_peak, 10 sub-steps per T_s):
* RL + harmonic loads, open-loop feed-forward with step-to-step perturbations (so the
  202 us delay switching matters): ~1e-9 (both are exact up to the ODE tolerance).
* with the constant-power load, closed loop: ~3e-4 right after its switch-on, ~2e-5 in
  steady state (the CPL reference is held by a quadratic polynomial over each 25 us
  sub-step, the only approximation in the plant).
"""

import numpy as np
import pytest
from reference.abc_reference import AbcPlant
from reference.helpers import CPL, HARM, RL, LQRLoop, abc_no_load_state, scenario

from lrmpc_ros.model import plain_model, steady_state
from plant_sim_node.simulator import make_simulator
from plant_sim_node.transforms import park


def true_filter(sc):
    """True filter values computed here from the nominal ones and the Uncertainty."""
    d = sc.dgs["dg1"]
    p, u = d.nominal, d.uncertainty
    return p.R_f * (1 + u.dR_rel), p.L_f * (1 + u.dL_rel), p.C_f * (1 + u.dC_rel)


def pieces_from_log(sim, u_init, delay):
    T_s = sim.T_s
    ua = sim.log.u_applied["dg1"]
    out, prev = [], np.asarray(u_init)
    for k in range(sim.log.n):
        tk = k * T_s
        out.append((tk, tk + delay, prev[0], prev[1]))
        out.append((tk + delay, tk + T_s, ua[k, 0], ua[k, 1]))
        prev = ua[k]
    return out


@pytest.mark.parametrize("signs", [(1, 1, 1), (-1, 1, -1)])
def test_open_loop_rl_and_harmonic_exact(signs):
    unc = dict(
        zip(
            ("dR_rel", "dL_rel", "dC_rel"),
            (0.1 * signs[0], 0.2 * signs[1], 0.1 * signs[2]),
            strict=True,
        )
    )
    sc = scenario([RL, HARM], duration=0.03, dg={"uncertainty": unc})
    sim = make_simulator(sc, seed=0)
    p = sim.nominal_params["dg1"]
    R, L, C = true_filter(sc)
    assert np.allclose(
        [R, L, C],
        [sim.true_params["dg1"].R_f, sim.true_params["dg1"].L_f, sim.true_params["dg1"].C_f],
    )
    model = plain_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s)
    rng = np.random.default_rng(1)
    u_init = sim.u_prev["dg1"]
    while not sim.done:  # steady-state feed-forward of the sampled load current + a dither
        m = sim.measure()["dg1"]
        _, u = steady_state(model, [p.v_peak, 0.0], m.i_o_dq)
        sim.make_step({"dg1": u + rng.uniform(-20.0, 20.0, 2)})
    log = sim.log
    plant = AbcPlant(R, L, C, p.f_0, p.V_base, sc.loads)
    y0 = abc_no_load_state(plant.n, p.v_peak, p.omega_0, C)
    v_ref, io_ref = plant.run(y0, pieces_from_log(sim, u_init, p.delay), log.t_fine)
    err_v = np.max(np.abs(v_ref - log.v_abc["dg1"]))
    err_i = np.max(np.abs(io_ref - log.i_o_abc["dg1"]))
    assert err_v < 1e-6 * p.v_peak, err_v
    assert err_i < 1e-5 * p.i_peak, err_i
    # the same comparison in dq (Park of the reference)
    d, q = park(v_ref, p.omega_0 * log.t_fine)
    assert np.max(np.abs(np.column_stack([d, q]) - log.v_dq_fine["dg1"])) < 1e-6 * p.v_peak
    # sensitivity: ignoring the delay in the reference is visible
    v0, _ = plant.run(y0, pieces_from_log(sim, u_init, 0.0), log.t_fine[log.t_fine < 0.012])
    n0 = v0.shape[1]
    assert np.max(np.abs(v0 - log.v_abc["dg1"][:, :n0])) > 1e-3 * p.v_peak


def test_closed_loop_with_constant_power_load():
    sc = scenario([RL, HARM, CPL], duration=0.045)
    sim = make_simulator(sc, seed=0)
    p = sim.nominal_params["dg1"]
    R, L, C = true_filter(sc)
    u_init = sim.u_prev["dg1"]
    ctl = LQRLoop(p, u_init)
    while not sim.done:
        m = sim.measure()["dg1"]
        sim.make_step({"dg1": ctl(sim.k, m.x, m.i_o_dq)})
    log = sim.log
    plant = AbcPlant(R, L, C, p.f_0, p.V_base, sc.loads)
    y0 = abc_no_load_state(plant.n, p.v_peak, p.omega_0, C)
    v_ref, io_ref, cmds = plant.run_closed_loop(
        y0, LQRLoop(p, u_init), log.n, p.T_s, p.delay, u_init, log.t_fine
    )
    err = np.max(np.abs(v_ref - log.v_abc["dg1"]), axis=0) / p.v_peak
    tf = log.t_fine
    before = tf < 0.015
    assert err[before].max() < 1e-8  # linear loads: exact
    assert err.max() < 1e-3  # < 0.1 % of v_peak everywhere, including the CPL switch-on
    assert err[tf >= 0.03].max() < 1e-4  # < 0.01 % once settled
    assert np.max(np.abs(io_ref - log.i_o_abc["dg1"])) < 1e-4 * p.i_peak
    assert np.max(np.abs(cmds - log.u_applied["dg1"])) < 1e-3 * p.v_peak
    # the CPL really draws its power in the closed loop (fundamental, at ~rated voltage)
    v = log.v_dq_fine["dg1"][-1]
    assert np.hypot(*v) == pytest.approx(p.v_peak, rel=0.05)
