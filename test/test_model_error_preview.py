"""lrmpc's preview of its model error (``mpc.lrmpc_w2: periodic``,
control/model_error_preview.py): the prediction one ripple period back, its residual
bound and the regime restart, the settings, and the closed loop that uses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import default_settings
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.control.model_error_preview import PREVIEWED_ROWS, ModelErrorPreview
from lrmpc_ros.control.tube_controller import TubeControllerConfig
from plant_sim_node.scenario import load_scenario

T_S, F_HZ, N = 250e-6, 60.0, 5
L2 = np.array([34.0, 34.0, 17.0, 19.0, 0.0, 0.0])
PERIOD = 1.0 / (6 * F_HZ * T_S)  # 11.57 samples: the 6 f ripple in the frame


def _periodic_error(j) -> np.ndarray:
    """An exactly periodic w_2 (rows v_d .. i_fq, then the exact stored-input rows): a
    constant, the 6 f ripple and its second harmonic, as the measured model error."""
    t = np.asarray(j, dtype=float)[..., None] * T_S
    w = 2 * math.pi * 6 * F_HZ
    offset = np.array([3.0, -19.0, 0.5, 1.5])
    ripple = np.array([8.0, 25.0, 1.2, 3.0]) * np.sin(w * t + np.array([0.1, 0.7, 1.3, 2.0]))
    second = np.array([2.0, 6.0, 0.4, 1.0]) * np.cos(2 * w * t + 0.3)
    return np.concatenate([offset + ripple + second, np.zeros(t.shape[:-1] + (2,))], axis=-1)


def _preview(gain=1.0, window=50, min_errors=20):
    return ModelErrorPreview(N, T_S, 6, L2, window, min_errors, 0.02, 2.0, gain)


def _established_at(regime_start: int, min_errors: int = 20) -> int:
    """The first step with a preview in use: the first prediction needs the periods
    floor(k - P) - 1 .. floor(k - P) + N + 1 of the regime (the newest known at k is
    k - 2), and its residual is scored 2 steps later; min_errors of them are needed."""
    first_prediction = math.ceil(regime_start + 1 + PERIOD)
    return first_prediction + min_errors - 1 + 2


def _none(step) -> bool:
    return step[0] is None and step[1] is None


def _feed(preview, ks, error=_periodic_error, change_at=()):
    """make_step at every k in ks with w_2 of period k-2 (None for the first two)."""
    out = {}
    for k in ks:
        w2 = error(k - 2) if k - 2 >= ks[0] else None
        out[k] = preview.make_step(k, w2, k in change_at, F_HZ)
    return out


def test_a_periodic_error_is_previewed_one_period_back_times_the_gain():
    """d_s at step k is gain x w_2(k + s) of a periodic w_2 to the cubic interpolation's
    error (4 taps at 11.6 samples a period: under 1 % of the ripple's amplitude), and the
    residual bound is then that interpolation error, clipped to the floor."""
    p = _preview(gain=0.5)
    got = _feed(p, range(0, 200))
    first = next(k for k, (d, _) in got.items() if d is not None)
    assert first == _established_at(0) == 34
    for k in (first, 120, 199):
        d, l2 = got[k]
        exact = _periodic_error(np.arange(k, k + N))[:, :PREVIEWED_ROWS]
        np.testing.assert_allclose(d, 0.5 * exact, atol=0.01 * 25.0)
        assert d.shape == (N, PREVIEWED_ROWS) and (l2[4:] == 0).all()
    # with gain 0.5 the residual is about half the error: its bound is the window maximum
    # of |w_2 - d_0|, clipped to [0.02, 2] x the design
    _, l2 = got[199]
    scored = [
        np.abs(_periodic_error(j)[:PREVIEWED_ROWS] - 0.5 * _periodic_error(j)[:PREVIEWED_ROWS])
        for j in range(199 - 2 - 49, 199 - 1)
    ]
    expected = np.clip(np.max(scored, axis=0), 0.02 * L2[:4], 2.0 * L2[:4])
    np.testing.assert_allclose(l2[:4], expected, rtol=0.03)


def test_a_change_restarts_the_regime_and_discards_the_periods_that_straddle_it():
    p = _preview()
    got = _feed(p, range(0, 160), change_at=(100,))
    assert got[99][0] is not None
    # periods up to 100 hold samples from before the change: the regime starts at 101
    after = [k for k in range(100, 160) if got[k][0] is not None]
    assert after and after[0] == _established_at(101) == 135
    assert all(_none(got[k]) for k in range(100, after[0]))


def test_no_preview_without_the_errors_of_the_regime_or_at_a_gap():
    p = _preview()
    got = _feed(p, range(0, 34))
    assert all(_none(step) for step in got.values())  # 20 residuals are in at step 34
    late = _preview()
    got = _feed(late, list(range(0, 60)) + list(range(80, 120)))  # a jump in the steps
    assert got[59][0] is not None
    # the periods from 78 on are a new regime: its own residuals before a preview
    assert all(_none(got[k]) for k in range(80, _established_at(78)))
    assert got[_established_at(78)][0] is not None


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="gain"):
        _preview(gain=0.0)
    with pytest.raises(ValueError, match="min_errors"):
        _preview(window=10, min_errors=20)
    with pytest.raises(ValueError, match="mpc.lrmpc_w2_preview_gain"):
        TubeControllerConfig(lrmpc_w2="periodic", lrmpc_w2_preview_gain=1.5)
    with pytest.raises(ValueError, match="mpc.lrmpc_w2 must be one of"):
        TubeControllerConfig(lrmpc_w2="preview")


def _run(controller, scenario="table2-5-11-13-thd44.62", **overrides):
    sc = load_scenario(scenario)
    settings = default_settings(sc.dg_names, controller)
    for dg in sc.dg_names:
        settings[dg]["lrmpc"].update(overrides)
    rec, timing = run_inprocess(sc, controller, 0, settings, progress=False)
    return summarize(rec, **timing)["dgs"]["dg1"], rec.dgs["dg1"]


@pytest.mark.slow
def test_lrmpc_with_w2_previewed_is_tighter_covered_and_cleaner():
    """table2-5-11-13-thd44.62 at the shipped plant: with half of w_2 previewed lrmpc's
    learned sets still cover >= 99 % of their steps, its steady-state v_d tightening is at
    most a quarter of rmpc's (measured 0.224; 0.343 with the learned W_2 alone) and the
    THD is lower than with the learned W_2 (measured 0.882 against 1.652 %). The steps
    that previewed w_2 have a smaller W_2 than the learned |w_2| bound would give."""
    periodic, rec = _run("lrmpc", **{"mpc.lrmpc_w2": "periodic"})
    learned, _ = _run("lrmpc")
    rmpc, _ = _run("rmpc")
    ratio = periodic["tube"]["v_d"]["mean_thd_window"] / rmpc["tube"]["v_d"]["mean_thd_window"]
    assert ratio <= 0.25
    assert periodic["w_coverage_learned"] >= 0.99
    assert periodic["fallbacks"] == 0 and periodic["constraint_violations"] == 0
    assert periodic["thd_percent"] < learned["thd_percent"]
    assert 0.5 < periodic["w2_preview_share"] < 0.8  # after ~115 steps of each regime
    previewed = rec["w2_previewed"] == 1.0
    margin = rec["margin.v_d"]
    assert np.nanmean(margin[previewed]) < learned["tube"]["v_d"]["mean_thd_window"]


@pytest.mark.slow
def test_no_preview_under_droop():
    """two-dg-droop: a DG whose frame speed comes from the droop stage never previews w_2
    (previewed, it took the network from 0.028 to 0.289 %, degraded): from its first step
    on it runs the plain QP, so the run is the learned setting's bit for bit."""
    periodic, rec = _run("lrmpc", "two-dg-droop", **{"mpc.lrmpc_w2": "periodic"})
    learned, rec_learned = _run("lrmpc", "two-dg-droop")
    assert "w2_previewed" not in rec and "w2_preview_share" not in periodic
    for key in ("thd_percent", "fallbacks", "w_coverage", "v_d_rms_error"):
        assert periodic[key] == learned[key], key
    np.testing.assert_array_equal(rec["u"], rec_learned["u"])
