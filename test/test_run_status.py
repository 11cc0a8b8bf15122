"""Honest run status and disturbance coverage (issue 14): summary status, reasons, exit
codes, the exact w in W test and the controllers' per-step w_inside."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.apps.results.summary import EXIT_CODES, exit_code, summarize
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.tube_controller import MicrogridTubeController
from lrmpc_ros.model import delay_augmented_model
from lrmpc_ros.tube import BoxDisturbance
from plant_sim_node.scenario import parse_scenario

P = DGParameters()


def _record(x: np.ndarray, violation=None, status=None) -> RunRecord:
    n = x.shape[0]
    t = np.arange(n) * 250e-6
    r = np.tile([P.v_peak, 0.0], (n, 1))
    d = {
        "t": t,
        "x_meas": x,
        "x_true": x,
        "r": r,
        "status": np.zeros(n) if status is None else status,
        "step_time_us": np.full(n, 10.0),
        "missed": np.zeros(n),
        "violation": np.zeros(n) if violation is None else violation,
        "w_inside": np.r_[np.nan, np.ones(n - 2), 0.0],
    }
    meta = {
        "scenario": "synthetic",
        "controller": "rmpc",
        "mode": "inprocess",
        "seed": 0,
        "T_s": 250e-6,
        "f0": 60.0,
        "thd_window_s": [0.0, n * 250e-6],
        "thd_max_order": 50,
        "fine_dt": 25e-6,
    }
    return RunRecord(meta=meta, dgs={"dg1": d})


def _steady(n=400, ripple=2.0):
    k = np.arange(n)
    x = np.zeros((n, 4))
    x[:, 0] = P.v_peak + ripple * np.sin(2 * np.pi * 360 * k * 250e-6)
    return x


def test_healthy_run_is_ok_with_coverage():
    s = summarize(_record(_steady()))
    assert s["status"] == "ok" and s["status_reasons"] == {}
    # 399 defined steps (the first is NaN), the last one outside
    assert s["dgs"]["dg1"]["w_coverage"] == pytest.approx(398 / 399)
    assert exit_code(s["status"]) == 0


def test_a_few_violations_degrade_persistent_ones_are_unstable():
    viol = np.zeros(400)
    viol[100:105] = 1
    s = summarize(_record(_steady(), violation=viol))
    assert s["status"] == "degraded"
    assert "outside X on 5 of 400" in s["status_reasons"]["dg1"][0]
    viol[200:230] = 1
    s = summarize(_record(_steady(), violation=viol))
    assert s["status"] == "unstable" and exit_code("unstable") == EXIT_CODES["unstable"] != 0


def test_fallbacks_beyond_threshold_degrade():
    status = np.zeros(400)
    status[:8] = 2  # ancillary on 8 of 400 steps = 2 %: not beyond the threshold
    assert summarize(_record(_steady(), status=status))["status"] == "ok"
    status[:9] = 2
    s = summarize(_record(_steady(), status=status))
    assert s["status"] == "degraded" and "fallbacks on 9 of 400" in s["status_reasons"]["dg1"][0]


def test_growing_oscillation_is_unstable_before_any_violation():
    n = 400
    x = _steady(n, ripple=0.0)
    k = np.arange(n)
    x[:, 0] += 2.0 * np.exp(k / 100.0) * np.sin(2 * np.pi * 1900 * k * 250e-6)
    assert np.abs(x[:, 0]).max() < 1.5 * P.v_peak  # inside X all along
    s = summarize(_record(x))
    assert s["status"] == "unstable"
    assert "grows" in s["status_reasons"]["dg1"][0]


def test_non_completed_status_is_kept_and_codes_differ():
    s = summarize(_record(_steady()), status="interrupted")
    assert s["status"] == "interrupted"
    assert exit_code("interrupted") == 130 and exit_code("failed") == 1
    assert len({exit_code(k) for k in ("ok", "degraded", "unstable", "failed")}) == 4


def test_membership_equals_the_lp_reference():
    m = delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay)
    d = BoxDisturbance(w1_halfwidths=np.full(2, 60.0), L2=np.array([34.0, 30, 17, 19, 0, 0]))
    test = d.membership(m.E)
    rng = np.random.default_rng(3)
    inside = 0
    for i in range(300):
        h1 = rng.uniform(0, 60, 2)
        w = np.zeros(6)
        w[:4] = rng.normal(0, 40, 4)
        if i % 60 == 0:
            w[4] = 1e-3  # the stored input is exact: any error there is outside
        ref = d.zonotope(m.E, h1).contains(w)
        assert test.contains(w, h1) == ref
        inside += ref
        h2 = rng.uniform(0.0, 1.0, 6) * d.L2_vector(6)  # a learned L2 (0 where the design is)
        assert test.contains(w, h1, h2) == d.zonotope(m.E, h1, h2).contains(w)
    assert 30 < inside < 270  # both outcomes exercised


def test_controller_w_inside_against_its_own_model():
    """Plant = the controller's model plus a disturbance: inside W when E dw + w2 is in
    W, outside when it is not; NaN at the first step."""
    ctrl = MicrogridTubeController("rmpc", P)
    m = ctrl.model
    z = np.zeros(6)
    _, u0 = ctrl.mpc.steady_state(np.array([P.v_peak, 0.0]), np.zeros(2))
    z[4:] = u0
    z[:4] = np.linalg.solve(np.eye(4) - m.A[:4, :4], m.A[:4, 4:] @ u0 + m.B[:4] @ u0)
    i_o = np.array([300.0, -50.0])
    flags = []
    rng = np.random.default_rng(0)
    for k in range(30):
        out = ctrl.make_step(ControllerInput(k, k * P.T_s, z[:4], i_o, [P.v_peak, 0.0]))
        flags.append(out.extra["w_inside"])
        big = k == 20
        dw = np.full(2, 200.0) if big else rng.uniform(-30, 30, 2)
        w2 = np.zeros(6)
        w2[:4] = rng.uniform(-0.5, 0.5, 4) * ctrl.L2[:4]
        z = m.A @ z + m.B @ out.u + m.E @ (i_o + dw) + w2
    assert np.isnan(flags[0])
    assert flags[21] == 0.0
    assert all(f == 1.0 for i, f in enumerate(flags[1:], start=1) if i != 21)


def test_plant_far_outside_the_box_is_unstable():
    d = yaml.safe_load((config_dir() / "scenarios" / "single-dg-harmonic.yaml").read_text())
    d = copy.deepcopy(d)
    d["duration"] = 0.1
    d["metrics"]["thd_window"] = [0.05, 0.1]
    d["dgs"]["dg1"]["uncertainty"] = {"dR_rel": 0.0, "dL_rel": -0.6, "dC_rel": 0.0}
    sc = parse_scenario(d, source="far-outside")
    rec, timing = run_inprocess(sc, "mpc", 0, progress=False)
    s = summarize(rec, **timing)
    assert s["status"] == "unstable" and exit_code(s["status"]) != 0
