"""The 11th/13th harmonics (issue 11/14): the closed loop's output impedance |V_h / I_h|
at 660 and 780 Hz, measured on the simulated plant (abc waveforms of the fine grid) on
table2-5-11-13-thd52.71, against the bare LC filter's impedance
|(R + j w L) / (1 - w^2 L C + j w R C)| of the same (true) filter with a stiff inverter.

The feedback alone amplifies them: mpc (robust stage weights) 0.69 and 0.92 ohm against
0.64 and 0.86 ohm of the bare filter (7 % above), rmpc / lrmpc with the robust ancillary
K more (docs/robustness.md). lrmpc's learned ripple input (mpc.harmonic_compensation,
docs/harmonics.md) brings its impedance far below the filter's; mpc, which has none,
stays an expected failure.
"""

from __future__ import annotations

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from plant_sim_node.scenario import load_scenario

SCENARIO = "table2-5-11-13-thd52.71"


def lc_filter_impedance(p, f_hz: float) -> float:
    """|v / i_o| of the LC filter fed by an ideal voltage source (per phase, abc)."""
    w = 2 * np.pi * f_hz
    z = (p.R_f + 1j * w * p.L_f) / (1 - w**2 * p.L_f * p.C_f + 1j * w * p.R_f * p.C_f)
    return float(abs(z))


def measured_impedance(rec, f_hz: float, window=(0.1, 0.2)) -> float:
    """|V(f) / I_o(f)| of phase a over ``window`` (whole cycles of 60 Hz) by FFT."""
    t = rec.fine["t"]
    m = (t >= window[0] - 1e-12) & (t < window[1] - 1e-12)
    v, i = rec.fine["dg1.v_abc"][0, m], rec.fine["dg1.i_o_abc"][0, m]
    f = np.fft.rfftfreq(m.sum(), t[1] - t[0])
    k = int(np.argmin(np.abs(f - f_hz)))
    assert abs(f[k] - f_hz) < 1e-6
    return float(abs(np.fft.rfft(v)[k]) / abs(np.fft.rfft(i)[k]))


def test_lc_filter_impedance_formula():
    """At low frequency the filter is its inductance, at resonance the impedance peaks."""
    sc = load_scenario(SCENARIO)
    p = sc.dgs["dg1"].true_params
    assert lc_filter_impedance(p, 1.0) == pytest.approx(
        abs(p.R_f + 1j * 2 * np.pi * p.L_f), rel=1e-3
    )
    f_res = 1 / (2 * np.pi * np.sqrt(p.L_f * p.C_f))
    assert lc_filter_impedance(p, f_res) > 50 * lc_filter_impedance(p, 60.0)


@pytest.mark.parametrize(
    "controller",
    [
        pytest.param(
            "mpc",
            marks=pytest.mark.xfail(
                strict=True, reason="mpc's feedback amplifies the 11th/13th (no compensation)"
            ),
        ),
        "lrmpc",
    ],
)
def test_closed_loop_does_not_amplify_11th_and_13th(controller):
    sc = load_scenario(SCENARIO)
    rec, _ = run_inprocess(sc, controller, 0, progress=False)
    p = sc.dgs["dg1"].true_params
    for order in (11, 13):
        f = order * sc.f_0
        assert measured_impedance(rec, f) <= lc_filter_impedance(p, f)
