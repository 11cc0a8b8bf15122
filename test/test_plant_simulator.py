"""Simulator API: measurement noise, repeatability, delay timing, saturation, events, log."""

import math

import numpy as np
import pytest
from reference.helpers import (
    CPL,
    HARM,
    RL,
    LQRLoop,
    no_load_inverter_voltage,
    run_closed_loop,
    scenario,
)

from lrmpc_ros.common import metrics
from lrmpc_ros.common.signals import Measurement
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator


def test_api_basics():
    sim = make_simulator("single-dg-harmonic", seed=0)
    assert sim.dg_names == ("dg1",)
    assert sim.k == 0 and sim.t == 0.0 and sim.n_steps == 800 and not sim.done
    m = sim.measure()
    assert set(m) == {"dg1"} and isinstance(m["dg1"], Measurement)
    me = m["dg1"]
    assert me.k == 0 and me.t == 0.0 and me.theta == 0.0
    assert (
        me.x.shape == (4,)
        and np.array_equal(me.x[:2], me.v_dq)
        and np.array_equal(me.x[2:], me.i_f_dq)
    )
    assert me.v_dq[0] == pytest.approx(sim.nominal_params["dg1"].v_peak, abs=1.0)
    with pytest.raises(ValueError):
        me.v_dq[0] = 1.0  # read-only
    sim.make_step({"dg1": sim.u_prev["dg1"]})
    assert sim.k == 1 and sim.t == pytest.approx(250e-6)
    assert sim.measure()["dg1"].theta == pytest.approx(2 * math.pi * 60 * 250e-6)
    with pytest.raises(ValueError, match="dg1"):
        sim.make_step({})
    with pytest.raises(ValueError, match="finite"):
        sim.make_step({"dg1": [np.nan, 0.0]})


def test_initial_steady_state_is_exact_on_the_true_plant():
    sc = scenario([], duration=0.02)
    sim = make_simulator(sc, seed=0)
    pt = sim.true_params["dg1"]
    u = no_load_inverter_voltage(pt.R_f, pt.L_f, pt.C_f, pt.omega_0, pt.v_peak)
    assert np.allclose(sim.u_prev["dg1"], u, rtol=1e-12)
    while not sim.done:
        sim.make_step({"dg1": u})
    x = sim.log.x["dg1"]
    assert np.max(np.abs(x[:, 0] - pt.v_peak)) < 1e-9 * pt.v_peak and np.max(np.abs(x[:, 1])) < 1e-9
    zero = make_simulator(scenario([], duration=0.001, dg={"initial_state": "zero"}))
    assert np.all(zero.state("dg1") == 0) and np.all(zero.u_prev["dg1"] == 0)


def test_measurement_noise_repeatable_and_deterministic():
    sc = scenario([RL], duration=0.2, noise=0.01)
    a, b, c = (make_simulator(sc, seed=s) for s in (7, 7, 8))
    m1 = a.measure()["dg1"]
    m2 = a.measure()["dg1"]
    assert m1 is m2 or np.array_equal(m1.x, m2.x)  # same k -> same sample
    for sim in (a, b, c):
        run_closed_loop(sim)
    ma, mb, mc = (s.log.measured["dg1"] for s in (a, b, c))
    assert np.array_equal(ma, mb) and not np.array_equal(ma, mc)
    assert np.array_equal(a.log.x["dg1"], b.log.x["dg1"])
    assert np.array_equal(ma[0, :4], m1.x)
    noise = ma - np.column_stack([a.log.x["dg1"], a.log.i_o["dg1"]])
    assert noise.std(axis=0) == pytest.approx(np.full(6, 0.1), rel=0.1)  # variance 0.01 V^2, A^2
    assert noise.var() == pytest.approx(0.01, rel=0.05) and abs(noise.mean()) < 0.005


def test_noise_in_per_unit():
    sc = scenario([], duration=0.25, noise=0.01)
    sc_pu = scenario([], duration=0.25, measurement_noise={"variance": 0.01, "unit": "pu"})
    sim = make_simulator(sc_pu, seed=1)
    p = sim.nominal_params["dg1"]
    u = sim.u_prev["dg1"]
    while not sim.done:
        sim.make_step({"dg1": u})
    n = sim.log.measured["dg1"] - np.column_stack([sim.log.x["dg1"], sim.log.i_o["dg1"]])
    s = n.std(axis=0)
    assert s[:2] == pytest.approx(np.full(2, 0.1 * p.v_peak), rel=0.05)
    assert s[2:] == pytest.approx(np.full(4, 0.1 * p.i_peak), rel=0.05)
    assert sc.measurement_noise.unit == "SI"


def test_command_takes_effect_after_the_delay():
    sc = scenario([RL], duration=0.01)
    runs = []
    for du in (0.0, 30.0):
        sim = make_simulator(sc, seed=0)
        u0 = sim.u_prev["dg1"]
        for _ in range(10):
            sim.make_step({"dg1": u0})
        sim.make_step({"dg1": u0 + du})  # k = 10: affects t >= 10 T_s + 202 us
        sim.make_step({"dg1": u0})
        runs.append(sim.log.v_dq_fine["dg1"])
    a, b = runs
    t = np.arange(a.shape[0]) * 25e-6
    same = t <= 10 * 250e-6 + 200e-6 + 1e-12  # fine samples up to 200 us after t_10
    assert np.array_equal(a[same], b[same])
    assert np.max(np.abs(a[~same] - b[~same])) > 1e-3


def test_saturation_to_the_circle():
    sim = make_simulator(scenario([], duration=0.002), seed=0)
    umax = sim.true_params["dg1"].u_max
    assert umax == pytest.approx(2000 / math.sqrt(3))
    sim.make_step({"dg1": [3000.0, 4000.0]})
    sim.make_step({"dg1": [500.0, 0.0]})
    sim.make_step({"dg1": [0.0, -umax * 1.0001]})
    ua = sim.log.u_applied["dg1"]
    assert np.hypot(*ua[0]) == pytest.approx(umax) and ua[0, 1] / ua[0, 0] == pytest.approx(4 / 3)
    assert np.array_equal(ua[1], [500.0, 0.0])
    assert sim.log.saturated["dg1"].tolist() == [True, False, True]
    assert sim.log.saturation_count["dg1"] == 2
    assert np.array_equal(sim.log.u_cmd["dg1"][0], [3000.0, 4000.0])


def test_fast_paths_equal_the_substep_loop():
    """Events inside a period, a CPL and a t_off: the composed maps equal the plain loop."""
    loads = [
        dict(RL, t_on=0.00503),  # rounds to 5.0 ms + 25 us: inside a period
        dict(HARM, t_off=0.0180125),
        dict(CPL, t_on=0.01, t_off=0.0225),
    ]
    sc = scenario(loads, duration=0.03)
    a = make_simulator(sc, seed=0)
    b = make_simulator(sc, seed=0, force_substep_loop=True)
    run_closed_loop(a)
    run_closed_loop(b)
    va, vb = a.log.v_abc["dg1"], b.log.v_abc["dg1"]
    assert np.max(np.abs(va - vb)) < 1e-9 * 490
    ev = [(round(t * 1e6), s.split()[0] + " " + s.split()[1]) for t, s in a.log.events]
    assert ev == [
        (5025, "z1 on"),
        (10000, "nl1 on"),
        (10000, "cpl1 on"),
        (18025, "nl1 off"),
        (22500, "cpl1 off"),
    ]
    io = a.log.i_o_dq_fine["dg1"]
    j = 5025 // 25
    assert np.all(io[j - 1] == 0.0)  # the RL current starts from zero at its switching instant
    tf = a.log.t_fine
    after = tf >= 0.0225
    # after both off only the RL load draws: its current is continuous and the exosystem is out
    assert np.max(np.abs(np.diff(io[after], axis=0))) < 50.0


def test_log_shapes_and_thd_on_a_scenario():
    sim = make_simulator(load_scenario("single-dg-harmonic"), seed=0)
    run_closed_loop(sim)
    log = sim.log
    K = sim.n_steps
    assert (
        log.t.shape == (K,) and log.x["dg1"].shape == (K, 4) and log.measured["dg1"].shape == (K, 6)
    )
    assert log.u_cmd["dg1"].shape == (K, 2) and log.t_fine.shape == (10 * K,)
    assert log.v_abc["dg1"].shape == (3, 10 * K) and log.i_o_abc["dg1"].shape == (3, 10 * K)
    assert np.allclose(np.diff(log.t_fine), 25e-6) and log.fs_fine == pytest.approx(40_000.0)
    assert [e[0] for e in log.events] == pytest.approx([0.05, 0.07])
    assert log.violation["dg1"].shape == (K,) and log.violation["dg1"].dtype == bool
    s = metrics.summary(sim)
    d = s["dgs"]["dg1"]
    assert s["thd_window"] == [0.1, 0.2]
    assert 0.5 < d["thd_mean"] < 10.0 and len({d["thd_a"], d["thd_b"], d["thd_c"]}) >= 1
    r = metrics.voltage_thd(log, "dg1", scenario=sim.scenario)
    assert r.mean == pytest.approx(d["thd_mean"]) and r.n_cycles == 6
    arrays = log.as_arrays()
    assert arrays["dg1/v_abc"].shape == (3, 10 * K) and len(arrays["events"]) == 2
    # stepping past the scenario's end grows the log
    sim.make_step({"dg1": sim.u_prev["dg1"]})
    assert log.n == K + 1 and log.v_abc["dg1"].shape == (3, 10 * (K + 1))


def test_violation_flags_against_limits():
    sc = scenario([], duration=0.002, dg={"limits": {"v_d": [0.0, 480.0]}})
    sim = make_simulator(sc, seed=0)
    ctl = LQRLoop(sim.nominal_params["dg1"], sim.u_prev["dg1"])
    while not sim.done:
        m = sim.measure()["dg1"]
        sim.make_step({"dg1": ctl(sim.k, m.x, m.i_o_dq)})
    assert sim.log.violation["dg1"].all() and sim.log.violation_count["dg1"] == sim.n_steps


def test_log_steps_equal_the_whole_run_properties_sliced():
    """SimulationLog.steps (the plant node's truth blocks) computes the derived fields on
    a block's rows only: every value equals the whole-run property's, bit for bit."""
    sim = make_simulator(load_scenario("two-dg-droop"), seed=0)
    for _ in range(30):
        meas = sim.measure()
        sim.make_step({dg: sim.u_prev[dg] * (1.0 + 1e-3 * sim.k) for dg in meas})
    log = sim.log
    names = ("x", "i_o", "u_cmd", "u_applied", "saturated", "violation", "p", "q", "delta")
    for k0, k1 in ((0, 10), (10, 20), (25, 40)):  # the last one past the steps recorded
        block = log.steps(names, k0, k1)
        for name in names:
            whole = getattr(log, name)
            for dg in sim.dg_names:
                expected = whole[dg][k0:k1]
                assert block[name][dg].shape == expected.shape, (name, dg, k0)
                assert block[name][dg].tobytes() == expected.tobytes(), (name, dg, k0)
