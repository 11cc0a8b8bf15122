"""Droop core (droop_node/droop.py): LPF, droop line, units, virtual impedance, validation."""

import math

import numpy as np
import pytest

from droop_node.config import default_droop_file, droop_config, droop_parameters
from droop_node.droop import (
    DroopConfig,
    DroopController,
    FirstOrderLowPass,
    instantaneous_power,
)
from lrmpc_ros.common.dg import DGParameters

T_S = 250e-6
V_PEAK = 600.0 * math.sqrt(2.0 / 3.0)


def test_lowpass_step_response_is_the_analytic_first_order_response():
    lp = FirstOrderLowPass(10.0, T_S)
    k = np.arange(4000)
    y = np.array([lp.step(1.0) for _ in k])
    wc = 2 * math.pi * 10.0
    # the sample x_k is held over [t_k, t_k+1): y_k is the continuous response at (k+1) T_s
    assert np.max(np.abs(y - (1.0 - np.exp(-wc * (k + 1) * T_S)))) < 1e-12
    # time constant 1/wc = 15.9 ms: 63.2 % after 63.66 samples
    assert y[int(round(1.0 / (wc * T_S))) - 1] == pytest.approx(1 - math.exp(-1), abs=5e-3)
    assert lp.a == pytest.approx(math.exp(-wc * T_S), rel=1e-15)


def test_lowpass_cutoff_is_10_hz():
    lp = FirstOrderLowPass(10.0, T_S)
    # discrete response at the cut-off: -3 dB and -45 deg up to the O(w T_s) sampling effects
    H = lp.frequency_response(10.0)
    assert abs(H) == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    assert math.degrees(math.atan2(H.imag, H.real)) == pytest.approx(-45.0, abs=0.5)
    # a simulated 10 Hz sinusoid comes out with exactly that gain (steady state, 2 s)
    t = np.arange(int(2.0 / T_S)) * T_S
    x = np.sin(2 * math.pi * 10.0 * t)
    y = np.array([lp.step(v) for v in x])
    last = slice(len(t) - 4000, len(t))  # the last 10 periods
    amp = np.sqrt(2.0 * np.mean(y[last] ** 2))
    assert amp == pytest.approx(abs(H), rel=1e-4)
    # well above the cut-off it is first order: -20 dB/decade
    assert abs(lp.frequency_response(100.0)) == pytest.approx(0.0995, rel=2e-2)
    assert abs(lp.frequency_response(360.0)) == pytest.approx(10 / 360, rel=5e-2)


def test_instantaneous_power_convention():
    # P = 1.5 (v_d i_d + v_q i_q), Q = 1.5 (v_q i_d - v_d i_q): a lagging current gives Q > 0
    v = np.array([V_PEAK, 0.0])
    i = 400.0 * np.array([0.9, -math.sqrt(1 - 0.81)])
    P, Q = instantaneous_power(v, i)
    assert P == pytest.approx(1.5 * V_PEAK * 360.0)
    assert Q == pytest.approx(1.5 * V_PEAK * 400.0 * math.sqrt(0.19))
    # frame invariant
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    assert instantaneous_power(R @ v, R @ i) == pytest.approx((P, Q), rel=1e-12)


@pytest.mark.parametrize("m, n", [(0.6, 0.5), (0.9, 0.87)])
def test_droop_line_for_constant_power(m, n):
    cfg = DroopConfig(m=m, n=n)
    ctl = DroopController(cfg)
    v = np.array([V_PEAK, 0.0])
    i = np.array([500.0, -120.0])
    P, Q = instantaneous_power(v, i)
    for _ in range(int(1.0 / T_S)):  # 1 s = 63 time constants
        out = ctl.make_step(v, i)
    assert out.p == pytest.approx(P) and out.q == pytest.approx(Q)
    assert out.p_filtered == pytest.approx(P, rel=1e-12)
    assert out.q_filtered == pytest.approx(Q, rel=1e-12)
    m_si = m * 1e-6  # Hz/MW -> Hz/W
    n_si = n * 1e3 * math.sqrt(2 / 3) * (600 / 13800) * 1e-6  # kV/MVAr (13.8 kV) -> dq V/var
    assert out.f_hz == pytest.approx(60.0 - m_si * P, abs=1e-12)
    assert out.v_ref[0] == pytest.approx(V_PEAK - n_si * Q, abs=1e-9)
    assert out.v_ref[1] == 0.0
    assert out.omega == pytest.approx(2 * math.pi * out.f_hz)
    assert (out.f_hz, out.v_ref[0]) == pytest.approx(cfg.droop_line(P, Q), abs=1e-9)
    with pytest.raises(ValueError):
        out.v_ref[0] = 1.0  # read-only
    # magnitudes at the paper's power level (docs/multi_dg.md)
    assert m_si * 0.3e6 == pytest.approx(0.18 * m / 0.6)  # Hz at 0.3 MW
    ctl.reset()
    assert ctl.make_step(v, i).p_filtered == pytest.approx((1 - ctl.lpf_p.a) * P)


def test_gain_units():
    def gains(**kw):
        c = DroopConfig(m=kw.pop("m", 0.6), n=kw.pop("n", 0.5), **kw)
        return c.m_hz_per_w, c.n_v_per_var

    assert gains()[0] == pytest.approx(0.6e-6)
    assert gains(m=0.6e-6, m_unit="Hz/W")[0] == pytest.approx(0.6e-6)
    assert gains(m=2 * math.pi * 0.6e-6, m_unit="rad/s/W")[0] == pytest.approx(0.6e-6)
    assert gains(m=0.03, m_unit="pu")[0] == pytest.approx(0.03 * 60 / 3e6)  # 3 % at 3 MW
    # n: the literal reading is negligible, the 13.8 kV kV/MVAr reading is 17.75 V per MVAr
    assert gains(n_unit="V/MVAr")[1] == pytest.approx(0.5e-6)
    assert gains()[1] * 1e6 == pytest.approx(17.75, rel=1e-3)
    assert gains(n=0.05, n_unit="pu")[1] == pytest.approx(0.05 * V_PEAK / 3e6)
    assert gains(n=2e-6, n_unit="V/var")[1] == 2e-6
    assert gains(n_unit="V/MVAr")[1] * 0.15e6 == pytest.approx(0.075)  # 0.075 V at 0.15 MVAr


def test_virtual_impedance():
    zb = 600.0**2 / 3e6
    ctl = DroopController(
        DroopConfig(m=0.6, n=0.0, virtual_resistance_pu_per_m=0.25, virtual_reactance_pu=0.05)
    )
    v = np.array([V_PEAK, 0.0])
    i = np.array([300.0, -100.0])
    out = ctl.make_step(v, i)
    rv, xv = 0.25 * 0.6 * zb, 0.05 * zb  # R_v = 0.25 pu per Hz/MW at m = 0.6 Hz/MW
    assert out.v_ref[0] == pytest.approx(V_PEAK - rv * i[0] + xv * i[1])
    assert out.v_ref[1] == pytest.approx(-rv * i[1] - xv * i[0])
    # with a filter on i_o: first-order response of the virtual drop
    ctl = DroopController(
        DroopConfig(
            m=0.6, n=0.0, virtual_resistance_pu_per_m=0.25, virtual_impedance_cutoff_hz=50.0
        )
    )
    ctl.make_step(v, np.zeros(2))
    out = ctl.make_step(v, i)
    a = math.exp(-2 * math.pi * 50 * T_S)
    assert out.v_ref[1] == pytest.approx(-rv * (1 - a) * i[1])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"m": -0.1}, "m"),
        ({"n": float("nan")}, "n"),
        ({"m_unit": "Hz/GW"}, "m_unit"),
        ({"n_unit": "V"}, "n_unit"),
        ({"cutoff_hz": 0.0}, "cutoff_hz"),
        ({"cutoff_hz": 3000.0}, "cutoff_hz"),
        ({"T_s": -1.0}, "T_s"),
        ({"f_n": "sixty"}, "f_n"),
        ({"virtual_resistance_pu_per_m": -1.0}, "virtual_resistance_pu_per_m"),
    ],
)
def test_config_validation_names_the_argument(kwargs, name):
    base = {"m": 0.6, "n": 0.5}
    with pytest.raises(ValueError, match=name):
        DroopConfig(**{**base, **kwargs})


def test_step_and_dict_validation():
    ctl = DroopController(DroopConfig(m=0.6, n=0.5))
    with pytest.raises(ValueError, match="v_dq"):
        ctl.make_step([1.0, np.nan], [0.0, 0.0])
    with pytest.raises(ValueError, match="i_o_dq"):
        ctl.make_step([1.0, 0.0], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="i_o_dq"):
        ctl.make_step([1.0, 0.0], "abc")
    with pytest.raises(ValueError, match="gain"):
        DroopConfig.from_dict({"m": 0.6, "n": 0.5, "gain": 1})
    with pytest.raises(ValueError, match="n"):
        DroopConfig.from_dict({"m": 0.6})
    with pytest.raises(ValueError, match="config"):
        DroopController({"m": 0.6, "n": 0.5})
    assert ctl.k == 0  # failed steps do not advance


def test_config_from_params_file_and_scenario_overrides(tmp_path):
    p = DGParameters()
    c1 = droop_config("dg1", p)  # config/droop.yaml
    c2 = droop_config("dg2", p)
    assert (c1.m, c1.n, c2.m, c2.n) == (0.6, 0.5, 0.9, 0.87)  # Table I
    assert c1.m_unit == "Hz/MW" and c1.n_unit == "kV/MVAr_hv" and c1.cutoff_hz == 10.0
    assert c1.V_n == pytest.approx(V_PEAK) and c1.T_s == p.T_s
    assert (c1.virtual_resistance_pu, c2.virtual_resistance_pu) == pytest.approx((0.15, 0.225))
    c = droop_config("dg2", p, overrides={"m": 1.2, "n_unit": "V/MVAr"})
    assert c.m == 1.2 and c.n == 0.87 and c.n_unit == "V/MVAr"
    f = tmp_path / "d.yaml"
    f.write_text("/**/droop:\n  ros__parameters: {m: 1.0, n: 1.0, cutoff_hz: 5.0}\n")
    assert droop_config("dg7", p, files=[f]).cutoff_hz == 5.0
    with pytest.raises(ValueError, match="dg7"):
        droop_config("dg7", p)  # no gains for dg7 in config/droop.yaml


def test_virtual_resistance_comes_from_one_rule_for_every_dg():
    """config/droop.yaml states R_v = 0.25 pu per Hz/MW * m once for all DGs: a DG it does not
    list (a dg3 node started by hand) gets the rule, not R_v = 0 (unstable on Table I's
    network), and a DG's own section gives only m and n."""
    p = DGParameters()
    for dg in ("dg1", "dg2"):
        assert set(droop_parameters([default_droop_file()], dg)) >= {"m", "n"}
    shared = droop_parameters([default_droop_file()], "dg3")  # what /dg3/droop reads
    assert "m" not in shared and shared["virtual_resistance_pu_per_m"] == 0.25
    c3 = droop_config("dg3", p, overrides={"m": 0.75, "n": 0.65})
    zb = 600.0**2 / 3e6
    assert c3.virtual_resistance_pu == pytest.approx(0.1875)
    assert c3.as_dict()["virtual_resistance_ohm"] == pytest.approx(0.1875 * zb)
    # the rule keeps the virtual drops R_v,i i_i equal at the intended sharing P_i ~ 1/m_i
    c1 = droop_config("dg1", p)
    share = np.array([1 / c1.m, 1 / c3.m]) / (1 / c1.m + 1 / c3.m)
    i_d = 600e3 * share / (1.5 * V_PEAK)  # 600 kW shared, at rated voltage
    drop = np.array([c1.virtual_resistance_pu, c3.virtual_resistance_pu]) * zb * i_d
    assert drop[0] == pytest.approx(drop[1]) and drop[0] > 0.5  # V, dq peak phase
    with pytest.raises(ValueError, match="virtual_resistance_pu"):
        DroopConfig.from_dict({"m": 0.6, "n": 0.5, "virtual_resistance_pu": 0.15})
