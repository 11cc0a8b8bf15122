"""lrmpc's learned W_2 (control/model_error.py): the realised model error of each period,
its running bound, and the closed loop that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.model_error import RealisedModelErrorBound
from lrmpc_ros.control.window_max import WindowMax
from lrmpc_ros.model import delay_augmented_model
from plant_sim_node.scenario import load_scenario

P = DGParameters()
M = delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay)
L2 = np.array([34.0, 34.0, 17.0, 19.0, 0.0, 0.0])


def _bound(window=50, min_errors=20, floor=0.02, cap=2.0):
    return RealisedModelErrorBound(M.A, M.B, M.E, L2, window, min_errors, floor, cap)


def _simulate(bound, w2, w_bar, k0=0):
    """z(k+1) = A z + B u + E w_bar(k) + w2(k) with random inputs; the bound sees z(k),
    w_bar(k-2) and u(k) as the controller does. Returns the L2 of every step."""
    rng = np.random.default_rng(1)
    z = np.zeros(6)
    out = []
    for j in range(len(w2)):
        k = k0 + j
        out.append(bound.make_step(k, z, w_bar[j - 2] if j >= 2 else None, change=False))
        u = rng.normal(0.0, 50.0, 2)
        bound.applied(k, u)
        z = M.A @ z + M.B @ u + M.E @ w_bar[j] + w2[j]
    return out


@pytest.mark.parametrize("window", [1, 7, 50])
def test_the_running_maximum_equals_a_brute_force_one(window):
    """WindowMax against the maximum of the last ``window`` rows since the restart, on rows
    with ties, a column always 0 (as the stored-input rows of L2) and restarts; the
    reduction over the ring runs only when the leaving row held a maximum that the
    entering one does not replace (never for the 0 column)."""
    rng = np.random.default_rng(3)
    ring = WindowMax(window, 3)
    since_restart: list[list[float]] = []
    for j in range(600):
        if j in (150, 151, 400):
            ring.restart()
            since_restart = []
        row = [float(rng.integers(0, 6)), float(rng.exponential()), 0.0]  # ties in column 0
        ring.add(row)
        since_restart.append(row)
        np.testing.assert_array_equal(ring.max, np.max(since_restart[-window:], axis=0))
        assert ring.count == min(len(since_restart), window)
    zero_only = WindowMax(window, 2)
    for _ in range(300):
        zero_only.add([0.0, 0.0])
    assert zero_only.recomputed == 0 and zero_only.max.tolist() == [0.0, 0.0]
    assert ring.recomputed < 600 - window


def test_the_learned_bound_is_the_window_maximum_of_the_realised_error():
    rng = np.random.default_rng(0)
    K = 120
    w2 = rng.uniform(-1.0, 1.0, (K, 6)) * np.array([5.0, 30.0, 1.0, 3.0, 0.0, 0.0])
    w_bar = rng.normal(0.0, 100.0, (K, 2))
    bound = _bound()
    got = _simulate(bound, w2, w_bar)
    # period j is scored at step j + 2; 20 errors (periods 0..19) are in at step 21
    assert all(g is None for g in got[:21]) and got[21] is not None
    for k in (21, 60, 119):
        scored = np.abs(w2[max(0, k - 2 - 49) : k - 1])  # the last 50 periods scored
        expected = np.clip(scored.max(axis=0), 0.02 * L2, 2.0 * L2)
        np.testing.assert_allclose(got[k], expected, rtol=1e-9, atol=1e-9)
    assert (got[-1][4:] == 0).all()  # the stored-input rows stay exact


def test_clipped_to_floor_and_cap_and_restarted_by_a_change():
    K = 60
    w2 = np.zeros((K, 6))
    w2[:, 1] = 200.0  # beyond twice the design on v_q
    bound = _bound(min_errors=10)
    got = _simulate(bound, w2, np.zeros((K, 2)))
    assert got[-1][1] == pytest.approx(2.0 * L2[1])
    assert got[-1][0] == pytest.approx(0.02 * L2[0])  # a zero error: the floor
    assert bound.make_step(K, np.zeros(6), None, change=True) is None  # a new regime


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="min_errors"):
        _bound(window=10, min_errors=20)
    with pytest.raises(ValueError, match="floor"):
        _bound(floor=1.5)
    with pytest.raises(ValueError, match="L2_design"):
        RealisedModelErrorBound(M.A, M.B, M.E, -L2, 10, 5, 0.0, 2.0)


@pytest.mark.slow
def test_lrmpc_with_the_learned_sets_is_tighter_and_covered():
    """single-dg-harmonic: lrmpc's realised disturbance stays inside its learned W on at
    least 99 % of the steps, and its steady-state v_d tightening is at most a quarter of
    rmpc's worst-case one (measured 0.216 with windows of 200 errors, 0.275 with 400;
    docs/preview.md section 3). The steps lrmpc flags as run on the design W (before 99
    errors of a regime are in) have exactly rmpc's margin, and the learned steps less;
    so their share bounds the ratio over the whole run from below."""
    sc = load_scenario("single-dg-harmonic")
    (lr, lr_rec), (rm, rm_rec) = (_summary_and_record(sc, c) for c in ("lrmpc", "rmpc"))
    lr, rm = lr["dgs"]["dg1"], rm["dgs"]["dg1"]
    assert lr["w_coverage"] >= 0.99 and lr["constraint_violations"] == 0
    ratio = lr["tube"]["v_d"]["mean_thd_window"] / rm["tube"]["v_d"]["mean_thd_window"]
    assert ratio <= 0.25
    design = lr_rec.dgs["dg1"]["design_w"] == 1.0
    margin, worst = lr_rec.dgs["dg1"]["margin.v_d"], rm_rec.dgs["dg1"]["margin.v_d"]
    assert 0.2 < design.mean() < 0.5  # the start and the two load events: ~100 steps each
    np.testing.assert_allclose(margin[design], worst[design], rtol=1e-12)
    assert (margin[~design] < worst[~design]).all()
    assert lr["design_w_share"] == design.mean()
    # the learned sets' own coverage: each period k-1 -> k scored against the set of k-1
    inside = lr_rec.dgs["dg1"]["w_inside"]
    scored = [inside[k] for k in range(1, design.size) if not design[k - 1]]
    assert lr["w_coverage_learned"] == pytest.approx(np.nanmean(scored), abs=1e-15)
    assert lr["w_coverage_learned"] >= 0.99  # measured 0.998: one miss, the load at 50 ms
    assert lr["tube"]["v_d"]["mean"] / rm["tube"]["v_d"]["mean"] >= lr["design_w_share"]


def _summary_and_record(sc, controller):
    rec, timing = run_inprocess(sc, controller, 0, progress=False)
    return summarize(rec, **timing), rec
