"""DG parameters (Table I) and the steady-state map used for offset-free tracking."""

import math

import numpy as np
import pytest

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.model import (
    delay_augmented_model,
    plain_model,
    steady_state,
    steady_state_operator,
)


def test_table_one_defaults_and_derived_values():
    p = DGParameters()
    assert (p.R_f, p.L_f, p.C_f, p.f_0) == (1.5e-3, 100e-6, 100e-6, 60.0)
    assert p.v_peak == pytest.approx(600 * math.sqrt(2 / 3))  # 489.898 V
    assert p.i_peak == pytest.approx(3e6 / (1.5 * 489.8979485566356))
    assert p.u_max == pytest.approx(2000 / math.sqrt(3))
    # LC resonance of the corrected filter: 1.59 kHz, below the 2 kHz Nyquist rate
    f_res = 1 / (2 * math.pi * math.sqrt(p.L_f * p.C_f))
    assert f_res == pytest.approx(1591.5, rel=1e-4)


@pytest.mark.parametrize(
    "key,value", [("L_f", 0.0), ("C_f", -1e-6), ("T_s", float("nan")), ("V_dc", "x")]
)
def test_bad_parameter_is_named(key, value):
    with pytest.raises(ValueError, match=key):
        DGParameters(**{key: value})


def test_unknown_parameter_rejected():
    with pytest.raises(ValueError, match="L_ff"):
        DGParameters.from_dict({"L_ff": 1e-4})


def test_delay_must_be_shorter_than_period():
    with pytest.raises(ValueError, match="delay"):
        DGParameters(delay=300e-6)


def test_uncertainty_applies_relative_deviation():
    t = Uncertainty(dR_rel=0.1, dL_rel=-0.2, dC_rel=0.1).apply(DGParameters())
    assert t.R_f == pytest.approx(1.65e-3)
    assert t.L_f == pytest.approx(80e-6)
    assert t.C_f == pytest.approx(110e-6)
    with pytest.raises(ValueError, match="dL_rel"):
        Uncertainty(dL_rel=1.0)


@pytest.mark.parametrize("augmented", [False, True])
def test_steady_state_is_a_fixed_point_with_load(augmented):
    p = DGParameters()
    args = (p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s)
    m = delay_augmented_model(*args, p.delay) if augmented else plain_model(*args)
    r = np.array([p.v_peak, 0.0])
    w = np.array([416.7, -201.9])  # 340 kVA at PF 0.9 on 600 V
    x_r, u_r = steady_state(m, r, w)
    np.testing.assert_allclose(m.step(x_r, u_r, w), x_r, atol=1e-9)
    np.testing.assert_allclose(m.C @ x_r, r, atol=1e-9)
    # analytic check in continuous time: i_f = i_o + j omega C v, u = v + (R + j omega L) i_f
    i_f = w + p.omega_0 * p.C_f * np.array([-r[1], r[0]])
    np.testing.assert_allclose(x_r[2:4], i_f, rtol=1e-9)
    u = r + p.R_f * i_f + p.omega_0 * p.L_f * np.array([-i_f[1], i_f[0]])
    np.testing.assert_allclose(u_r, u, rtol=1e-9)
    if augmented:
        np.testing.assert_allclose(x_r[4:], u_r, rtol=1e-12)
    Gxy, Gxw, Guy, Guw = steady_state_operator(m)
    np.testing.assert_allclose(Gxy @ r + Gxw @ w, x_r, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Guy @ r + Guw @ w, u_r, rtol=1e-9, atol=1e-9)


def test_steady_state_shape_errors_name_argument():
    p = DGParameters()
    m = plain_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s)
    with pytest.raises(ValueError, match="y_ref"):
        steady_state(m, [1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="w must"):
        steady_state(m, [1.0, 0.0], [0.0])
