"""lrmpc's preview (lrmpc_ros/control/preview.py) against independent references: the
interpolant's response by numerical integration of eq. (4), the voltage-matching ZOH
current by quadrature of its defining integral, the periodic prediction against the
signal itself, the coverage bookkeeping against a direct count."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.preview import (
    CANDIDATES,
    ARPredictor,
    MeanSelector,
    PeriodicPredictor,
    Preview,
    SampleHistory,
    ZOHInterpolation,
    cubic_weights,
    interpolant_response,
    voltage_matching_map,
)
from lrmpc_ros.control.tube_controller import MicrogridTubeController, TubeControllerConfig
from lrmpc_ros.model import continuous_matrices

P = DGParameters()
A_C, _, E_C = continuous_matrices(P.R_f, P.L_f, P.C_f, P.omega_0)
T = P.T_s


def _cubic(samples):
    """i(t) on [0, T]: the Lagrange cubic through samples at t = -T, 0, T, 2T."""
    return lambda t: cubic_weights(t / T) @ samples


def _response(current, t_end):
    """x(t_end) of dx/dt = A_c x + E_c i(t), x(0) = 0, by an 8th-order Runge-Kutta."""
    sol = solve_ivp(
        lambda t, x: A_C @ x + E_C @ current(t),
        (0.0, t_end),
        np.zeros(4),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
    )
    return sol.y[:, -1]


def test_cubic_weights_reproduce_cubics():
    for tau in (-1.0, 0.0, 0.3, 1.0, 1.7, 2.0):
        w = cubic_weights(tau)
        nodes = np.array([-1.0, 0.0, 1.0, 2.0])
        for p in range(4):
            assert w @ nodes**p == pytest.approx(tau**p, abs=1e-12)


def test_interpolant_response_equals_numerical_integration():
    rng = np.random.default_rng(1)
    G = interpolant_response(A_C, E_C, T)
    for _ in range(3):
        s = rng.normal(0.0, 300.0, (4, 2))
        exact = sum(G[m] @ s[m] for m in range(4))
        np.testing.assert_allclose(exact, _response(_cubic(s), T), rtol=1e-8, atol=1e-8)


def test_voltage_matching_map_minimises_the_voltage_error_over_the_interval():
    """H from one matrix exponential = the least-squares solution of the defining integral
    int_0^T ||v_w(t) - v_i(t)||^2 dt evaluated by 24-point Gauss-Legendre quadrature of
    numerically integrated responses."""
    H = voltage_matching_map(A_C, E_C, T)
    nodes, weights = np.polynomial.legendre.leggauss(24)
    ts, ws = 0.5 * T * (nodes + 1), 0.5 * T * weights
    rng = np.random.default_rng(2)
    s = rng.normal(400.0, 200.0, (4, 2))
    v_i = np.array([_response(_cubic(s), t)[:2] for t in ts])
    # v_w(t) is linear in w: columns for w = e_d, e_q
    v_unit = [np.array([_response(lambda _t, e=e: e, t)[:2] for t in ts]) for e in np.eye(2)]
    normal = np.array([[np.sum(ws[:, None] * va * vb) for vb in v_unit] for va in v_unit])
    rhs = np.array([np.sum(ws[:, None] * va * v_i) for va in v_unit])
    w_ref = np.linalg.solve(normal, rhs)
    w_map = sum(H[m] @ s[m] for m in range(4))
    np.testing.assert_allclose(w_map, w_ref, rtol=1e-7, atol=1e-6)


def test_a_constant_current_maps_to_itself_and_a_ramp_not_to_its_mean():
    H = voltage_matching_map(A_C, E_C, T)
    np.testing.assert_allclose(H.sum(axis=0), np.eye(2), atol=1e-12)
    ramp = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]) * 100.0
    w = sum(H[m] @ ramp[m] for m in range(4))
    # the capacitor voltage at the end of the interval reacts more to the earlier current
    # (the LC resonance turns the kernel over within T): not the mean 50 A
    assert abs(w[0] - 50.0) > 1.0


def test_zoh_interpolation_matrix_is_the_per_interval_map():
    H = voltage_matching_map(A_C, E_C, T)
    N = 5
    z = ZOHInterpolation(H, N)
    s = np.random.default_rng(3).normal(0.0, 100.0, (N + 3, 2))
    w = z(s)
    for j in range(N):
        np.testing.assert_allclose(w[j], z.interval(s[j : j + 4]), atol=1e-10)


def _ripple(k, f=60.0, amp=(30.0, 50.0), dc=(500.0, -200.0)):
    """A dq current with the 6 f and 12 f ripple of a 6-pulse load."""
    t = np.asarray(k, float) * T
    w = 2 * np.pi * 6 * f
    d = dc[0] + amp[0] * np.cos(w * t) + 0.3 * amp[0] * np.sin(2 * w * t)
    q = dc[1] + amp[1] * np.sin(w * t + 0.4) + 0.2 * amp[1] * np.cos(2 * w * t)
    return np.stack([d, q], axis=-1)


def _predictor(N=5):
    return PeriodicPredictor(N, T, 6, 8.0, 5.0, 60.0)


@pytest.mark.parametrize("f", [60.0, 59.7])
def test_periodic_prediction_of_a_periodic_current(f):
    """One period back, cubic interpolation: the error against the signal itself is the
    interpolation error only (< 1 % of the ripple amplitude at 4 kHz)."""
    N = 5
    pred = _predictor(N)
    for k in range(60):
        s, held, change = pred.make_step(k, _ripple(k, f), f)
    assert not held and not change
    truth = _ripple(np.arange(59 - 1, 59 + N + 2), f)
    np.testing.assert_allclose(s, truth, atol=0.5)
    assert np.max(np.abs(s - truth)) > 1e-6  # a prediction, not a copy


def test_a_load_step_is_detected_and_held_until_a_period_of_new_samples():
    N = 5
    pred = _predictor(N)
    for k in range(60):
        pred.make_step(k, _ripple(k), 60.0)
    s, held, change = pred.make_step(60, _ripple(60) + [150.0, -80.0], 60.0)
    assert change and held
    np.testing.assert_array_equal(s[0], s[1])  # i_o(k-1) is before the change: not used
    np.testing.assert_array_equal(s[2:], np.tile(s[1], (N + 1, 1)))
    lag = 1 / (6 * 60.0 * T)
    resumed = None
    for k in range(61, 100):
        _, held, change = pred.make_step(k, _ripple(k) + [150.0, -80.0], 60.0)
        assert not change
        if not held and resumed is None:
            resumed = k
    # the first step whose offset 1 needs post-change samples only: floor(k + 1 - lag) - 1 >= 60
    assert resumed == math.ceil(60 + lag)


def _selected(current, n=200):
    """The candidate the selector ends on for a current(k), with the periodic predictor
    and a GP stand-in that predicts 20 A too high."""
    pred, sel = _predictor(), MeanSelector(5, CANDIDATES, 0.5)
    cand = np.empty((4, 6, 2))
    for k in range(n):
        i_o = current(k)
        s, _, _ = pred.make_step(k, i_o, 60.0)
        cand[0], cand[1], cand[3] = i_o, s[2:], i_o  # no AR here
        cand[2] = current(np.arange(k + 1, k + 7)) + 20.0
        used = sel.make_step(k, i_o, cand, (False, True, True, True), [True] * 4)
    return CANDIDATES[used]


def test_the_selector_uses_the_prediction_that_pays_and_holds_a_current_that_does_not_repeat():
    rng = np.random.default_rng(4)
    assert _selected(lambda k: _ripple(k)) == "periodic"
    # constant plus noise: no candidate beats the hold by the factor min_skill
    assert (
        _selected(lambda k: np.array([300.0, 10.0]) + rng.normal(0, 0.1, np.shape(k) + (2,)))
        == "hold"
    )
    # a slow ramp with no ripple: the GP stand-in is off by 20 A, the periodic lags a period
    assert _selected(lambda k: np.stack([np.asarray(k) * 5.0, np.zeros(np.shape(k))], -1)) == "hold"


def test_coverage_is_scored_against_the_set_used_two_steps_earlier():
    """w1_inside of step k: the realised interval-0 current of step k-2 (the map applied
    to the measured samples k-3..k) minus the w_bar_0 planned at k-2, inside the
    half-widths used at k-2; the bound of the mean used is the largest such error."""
    cfg = _cfg(lrmpc_preview="hold", lrmpc_w1_min_errors=10)
    pv = Preview(A_C, E_C, T, 5, cfg)
    rng = np.random.default_rng(5)
    x = np.array([300.0, -50.0]) + rng.normal(0.0, 1.0, (60, 2))
    steps = [pv.make_step(k, x[k], 60.0) for k in range(60)]
    z = pv.zoh
    for k in range(3, 60):
        err = np.abs(z.interval(x[k - 3 : k + 1]) - steps[k - 2].w_bar[0])
        assert steps[k].w1_inside == float(np.all(err <= steps[k - 2].halfwidths)), k
    assert math.isnan(steps[2].w1_inside)
    errs = [np.abs(z.interval(x[k - 3 : k + 1]) - steps[k - 2].w_bar[0]) for k in range(3, 60)]
    hold = CANDIDATES.index("hold")
    assert pv.bounds.count(hold) == 57
    for n in (1, 57, 58):
        assert pv.bounds.established(n) == [pv.bounds.count(c) >= n for c in range(4)]
    assert pv.bounds.established(57)[hold] and not pv.bounds.established(58)[hold]
    np.testing.assert_allclose(pv.bounds.bound(hold), np.max(errs, axis=0), rtol=1e-12)
    np.testing.assert_array_equal(
        steps[-1].halfwidths, np.maximum(pv.bounds.bound(hold), cfg.lrmpc_w1_floor_a)
    )


def _cfg(**kw):
    return TubeControllerConfig(**kw)


def test_preview_w1_is_the_worst_case_until_enough_errors_then_the_largest_realised():
    # floor 2 A (the shipped 20 A is a robustness choice, docs/robustness.md): the
    # learning itself is what is checked here
    cfg = _cfg(
        lrmpc_preview="periodic", lrmpc_w1_min_errors=20, lrmpc_w1_window=50, lrmpc_w1_floor_a=2.0
    )
    pv = Preview(A_C, E_C, T, 5, cfg)
    rng = np.random.default_rng(6)
    steps = [pv.make_step(k, _ripple(k) + rng.normal(0, 0.1, 2), 60.0) for k in range(120)]
    assert np.all(steps[5].halfwidths == cfg.rmpc_w1_halfwidth_a)
    last = steps[-1]
    assert last.predicted
    assert np.all(last.halfwidths < 5.0) and np.all(last.halfwidths >= cfg.lrmpc_w1_floor_a)
    cov = np.nanmean([s.w1_inside for s in steps])
    assert cov > 0.95


def test_gp_mean_mode_uses_offsets_2_to_n_plus_2():
    cfg = _cfg(lrmpc_preview="gp", lrmpc_w1="gp")
    pv = Preview(A_C, E_C, T, 5, cfg)
    for k in range(40):
        pv.make_step(k, _ripple(k), 60.0)
    mean = np.vstack([_ripple(k) for k in range(39, 39 + 7)])  # estimate from <= 39 at k=40
    est = SimpleNamespace(
        valid=True,
        mean=mean,
        radius=np.full((7, 2), 1.0),
        dmu=np.zeros(2),
        dmu_revision=np.full(2, 0.5),
    )
    step = pv.make_step(40, _ripple(40), 60.0, est)
    assert step.predicted
    s = np.vstack([_ripple(39), _ripple(40), mean[1:7]])
    np.testing.assert_allclose(step.w_bar, pv.zoh(s), atol=1e-12)
    np.testing.assert_allclose(step.halfwidths, [cfg.lrmpc_w1_floor_a] * 2)  # 1.5 A < floor


def test_mpc_and_rmpc_hold_the_measurement_and_record_no_coverage():
    p = DGParameters()
    i_o = np.array([400.0, -120.0])
    inp = ControllerInput(
        0, 0.0, np.array([p.v_peak, 0.0, 400.0, -120.0]), i_o, np.array([p.v_peak, 0.0])
    )
    for kind in ("mpc", "rmpc"):
        c = MicrogridTubeController(kind, p)
        w_seq, hw, extra = c._disturbance(inp, i_o)
        np.testing.assert_array_equal(w_seq, np.tile(i_o, (5, 1)))
        assert hw is None and "w1_inside" not in extra


@pytest.mark.parametrize("key,value", [("lrmpc_preview", "arma"), ("lrmpc_w1", "chi2")])
def test_preview_settings_are_validated(key, value):
    with pytest.raises(ValueError, match=key):
        TubeControllerConfig(**{key: value})


def test_ar_forecasts_a_sum_of_sinusoids_exactly():
    """Two sinusoids plus a constant obey a linear recursion of order 4: the least-squares
    AR(12) forecasts them to rounding (the shipped order has room for six)."""
    hist = SampleHistory(128)
    ar = ARPredictor(5)
    for k in range(120):
        hist.push(k, _ripple(k))
    forecast = ar.make_step(119, hist)
    np.testing.assert_allclose(forecast, _ripple(np.arange(120, 126)), atol=1e-6)


def test_ar_waits_for_a_full_fit_window_of_the_regime():
    hist = SampleHistory(128)
    ar = ARPredictor(5)
    for k in range(107):
        hist.push(k, _ripple(k))
        assert ar.make_step(k, hist) is None
    hist.push(107, _ripple(107))
    assert ar.make_step(107, hist) is not None


@pytest.fixture(scope="module")
def harmonic_lrmpc_and_mpc():
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.results.summary import summarize
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario("single-dg-harmonic")
    out = {}
    for kind in ("lrmpc", "mpc"):
        rec, timing = run_inprocess(sc, kind, 0, None, progress=False)
        out[kind] = (rec, summarize(rec, **timing))
    return out


def test_closed_loop_coverage_is_recorded_and_the_preview_pays(harmonic_lrmpc_and_mpc):
    rec, s = harmonic_lrmpc_and_mpc["lrmpc"]
    d = s["dgs"]["dg1"]
    inside = rec.dgs["dg1"]["w1_inside"]
    # scored from k = 3 on (the interval of k-2 needs the samples k-3..k), except the
    # steps whose interval straddles a detected load change
    assert np.isnan(inside[:3]).all() and np.mean(np.isfinite(inside[3:])) > 0.98
    assert d["w1_coverage"] == pytest.approx(float(np.nanmean(inside)))
    assert d["w1_coverage"] >= 0.99
    rec_m, s_m = harmonic_lrmpc_and_mpc["mpc"]
    assert "w1_inside" not in rec_m.dgs["dg1"] and "w1_coverage" not in s_m["dgs"]["dg1"]
    # lrmpc below mpc; the margin was 0.8 points against the first round's stiff mpc
    # (3.2 %), against the robust mpc (2.84 %) it is 0.29 (docs/robustness.md)
    assert d["thd_percent"] < s_m["dgs"]["dg1"]["thd_percent"] - 0.2
