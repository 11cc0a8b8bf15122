"""The four controllers on the microgrid plant, closed loop, in one process.

Numbers asserted here come from the plant simulator (exact sub-step integration of the
uncertain LC filter with its loads) and the abc-frame THD of lrmpc_ros.common.metrics,
both tested against independent references in test_plant_*.py / test_metrics.py.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from reference.helpers import scenario

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.factory import make_controller
from lrmpc_ros.control.tube_controller import (
    MicrogridTubeController,
    TubeControllerConfig,
    parametric_envelope_bound,
)
from lrmpc_ros.model import delay_augmented_model, steady_state
from plant_sim_node.scenario import load_scenario

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def harmonic_runs():
    sc = load_scenario("single-dg-harmonic")
    out = {}
    for kind in ("pi", "mpc", "rmpc", "lrmpc"):
        rec, timing = run_inprocess(sc, kind, 0, None, progress=False)
        out[kind] = (rec, summarize(rec, **timing))
    return out


@pytest.mark.parametrize("kind", ["pi", "mpc", "rmpc", "lrmpc"])
def test_voltage_thd_below_ieee_limit(harmonic_runs, kind):
    s = harmonic_runs[kind][1]["dgs"]["dg1"]
    assert s["thd_percent"] < 5.0, s
    assert s["constraint_violations"] == 0 or kind == "pi"
    assert abs(s["v_d_mean_error"]) < 0.5


@pytest.mark.parametrize("kind", ["mpc", "rmpc", "lrmpc"])
def test_tube_controllers_never_fall_back_on_the_paper_scenario(harmonic_runs, kind):
    s = harmonic_runs[kind][1]["dgs"]["dg1"]
    assert s["fallbacks"] == 0, s["status_counts"]
    assert s["status_counts"]["optimal"] == harmonic_runs[kind][1]["steps"]


def test_learned_tube_is_tighter_than_worst_case(harmonic_runs):
    m_r = harmonic_runs["rmpc"][1]["dgs"]["dg1"]["tube"]
    m_l = harmonic_runs["lrmpc"][1]["dgs"]["dg1"]["tube"]
    for row in ("v_d", "v_q", "i_fd", "i_fq", "u"):
        assert m_l[row]["mean"] < m_r[row]["mean"], row
        # RMPC's set is fixed, so its margin is constant over the run
        assert m_r[row]["max"] - m_r[row]["min"] < 1e-9


def test_rmpc_applies_the_robust_ancillary_law_inside_its_tube():
    """With x~_0 free in S ('rpi'), a deviation x - x_r inside the tube costs the nominal
    plan nothing: x~_0 = x_r and the applied input is u_r + K (z - x_r), K the robust
    ancillary gain (not the LQR gain of the stage weights)."""
    params = DGParameters()
    cfg = TubeControllerConfig(reference_integral_gain=0.0)
    ctrl = MicrogridTubeController("rmpc", params, cfg)
    r, i_o = np.array([params.v_peak, 0.0]), np.array([300.0, -120.0])
    x_r, u_r = ctrl.mpc.steady_state(r, i_o)
    ctrl.make_step(ControllerInput(0, 0.0, x_r[:4], i_o, r))  # u(k-1) := u_r
    rng = np.random.default_rng(5)
    K = ctrl.mpc.design.K
    K_lqr = make_controller("mpc", params, {}).mpc.design.K
    u_prev = u_r
    for k in range(1, 6):
        x = x_r[:4] + rng.normal(0.0, [8.0, 8.0, 20.0, 20.0])
        out = ctrl.make_step(ControllerInput(k, k * params.T_s, x, i_o, r))
        dz = np.concatenate([x, u_prev]) - x_r
        feedback = K @ dz
        # within 20 % of the feedback term (the QP's tie-breaker on mu moves x~_0 a
        # little off x_r), and far from the LQR law of the stage weights
        error = np.linalg.norm(out.u - u_r - feedback)
        assert error < 0.2 * np.linalg.norm(feedback)
        assert np.linalg.norm(out.u - u_r - K_lqr @ dz) > 2 * error
        u_prev = out.u


@pytest.mark.parametrize("kind", ["pi", "rmpc", "lrmpc"])
def test_offset_free_tracking_under_constant_load(kind):
    """340 kVA RL load with dR, dL, dC on the true plant: mean error over the last
    25 ms below 0.1 V (0.02 % of v_peak); without the integral correction the
    nominal-model tube MPC misses by ~0.4 V (v_d) and ~1.6 V (v_q)."""
    sc = load_scenario(DATA / "single-dg-rl-only.yaml")
    rec, _ = run_inprocess(sc, kind, 0, None, progress=False)
    d = rec.dgs["dg1"]
    m = d["t"] >= 0.075
    err = d["x_true"][m, :2] - d["r"][m]
    assert np.all(np.abs(err.mean(axis=0)) < 0.1), err.mean(axis=0)
    if kind != "pi":
        settings = default_settings(["dg1"], kind)
        settings["dg1"]["lrmpc"]["mpc.reference_integral_gain"] = 0.0
        rec0, _ = run_inprocess(sc, kind, 0, settings, progress=False)
        e0 = rec0.dgs["dg1"]["x_true"][m, :2] - rec0.dgs["dg1"]["r"][m]
        assert np.abs(e0.mean(axis=0)).max() > 0.2  # the correction is what removes it


def test_parametric_bound_envelope_is_exact_at_a_vertex():
    """L_2 of the operating envelope with zero deviations equals the prediction error of
    the nominal model at the nominal steady state, evaluated on the worst vertex."""
    p = DGParameters()
    cfg = replace(
        TubeControllerConfig(),
        w2_load_current_pu=0.0,
        w2_reference_band_pu=0.0,
        w2_dv_pu=0.0,
        w2_di_pu=0.0,
        w2_du_pu=0.0,
    )
    L2 = parametric_envelope_bound(p, cfg)
    nom = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
    x_r, u_r = steady_state(nom, [p.v_peak, 0.0], [0.0, 0.0])
    worst = np.zeros(6)
    for sR in (-1, 0, 1):
        for sL in (-1, 0, 1):
            for sC in (-1, 0, 1):
                t = delay_augmented_model(
                    p.R_f * (1 + 0.1 * sR),
                    p.L_f * (1 + 0.2 * sL),
                    p.C_f * (1 + 0.1 * sC),
                    p.omega_0,
                    p.T_s,
                    p.delay,
                )
                w2 = t.A @ x_r + t.B @ u_r - x_r  # true one-step map minus the nominal fixed point
                worst = np.maximum(worst, np.abs(w2))
    np.testing.assert_allclose(L2, worst, rtol=1e-9, atol=1e-9)


def _inp(k, p, i_o=(0.0, 0.0), estimate=None):
    x = np.array([p.v_peak, 0.0, 0.0, p.omega_0 * p.C_f * p.v_peak])
    return ControllerInput(
        k, k * p.T_s, x, np.asarray(i_o, float), np.array([p.v_peak, 0.0]), estimate
    )


@pytest.mark.parametrize(
    "kind,expected",
    [
        ("infeasible", "candidate"),
        ("no_candidate", "ancillary"),
        ("non_finite", "candidate"),
        ("max_iter", "candidate"),
    ],
)
def test_each_fallback_yields_a_finite_admissible_command(kind, expected):
    p = DGParameters()
    c = MicrogridTubeController("rmpc", p)
    for k in range(3):
        assert c.make_step(_inp(k, p)).status == "optimal"
    c.mpc.force_failure(kind)
    out = c.make_step(_inp(3, p))
    assert out.status == expected and out.fallback
    assert np.all(np.isfinite(out.u))
    assert np.all(c.u_set.F @ out.u <= c.u_set.f + 1e-9)
    assert c.make_step(_inp(4, p)).status == "optimal"  # and it recovers


def test_lrmpc_without_estimate_uses_worst_case_set_and_says_so():
    p = DGParameters()
    c = MicrogridTubeController("lrmpc", p)
    out = c.make_step(_inp(0, p, estimate=None))
    assert out.extra["predicted"] == 0.0  # the first step: held, the worst-case W_1
    r = MicrogridTubeController("rmpc", p).make_step(_inp(0, p))
    assert out.margins["v_d"] == pytest.approx(r.margins["v_d"])


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("mpc.horizon", 0, "horizon"),
        ("mpc.r_u", 0.0, "r_u"),
        ("mpc.cost", "x", "cost"),
        ("mpc.q_v", -1.0, "q_v"),
        ("mpc.nope", 1.0, "mpc.nope"),
        ("mpc.reference_integral_gain", 1.5, "reference_integral_gain"),
    ],
)
def test_bad_controller_parameter_is_named(key, value, match):
    with pytest.raises(ValueError, match=match):
        make_controller("rmpc", DGParameters(), {key: value})


def test_unknown_controller_kind_is_rejected():
    with pytest.raises(ValueError, match="controller must be one of"):
        make_controller("lqr", DGParameters(), {})


def test_stack_uses_scenario_reference():
    """The stack (and so the run) tracks the scenario's dgs.dg1.reference, which here
    differs from the default (v_peak, 0)."""
    ref = [470.0, 12.5]
    assert ref != [DGParameters().v_peak, 0.0]
    sc = scenario(
        [],
        duration=0.05,
        dg={"reference": {"v_d": ref[0], "v_q": ref[1]}},
        metrics={"thd_window": [0.0, 0.05]},
    )
    st = build_dg_stack("pi", sc, "dg1", {})
    np.testing.assert_array_equal(st.reference(0.0), ref)
    rec, _ = run_inprocess(sc, "pi", 0, None, progress=False)
    d = rec.dgs["dg1"]
    assert (d["r"] == ref).all()
    assert np.abs(d["x_true"][-40:, :2].mean(axis=0) - ref).max() < 1.0  # and tracks it
