"""The learned ripple input (control/harmonic_compensation.py) against independent references.

* g_h against a time-domain simulation of the closed loop (DFT of the periodic steady state);
* the compensated loop (plant closed by K plus the resonators, written here as one real LTI
  matrix) Schur at the nominal plant and at every vertex of the box;
* on a linear plant with a periodic disturbance, the ripple removed;
* the bound on |u_h|, bad input, and the controller wiring (which controllers add it).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.harmonic_compensation import (
    HarmonicCompensator,
    compensated_orders,
    sequence_gain,
)
from lrmpc_ros.control.robust_design import box_vertices_rel, true_model
from lrmpc_ros.control.tube_controller import MicrogridTubeController, TubeControllerConfig

P = DGParameters()
BOX = (0.1, 0.2, 0.1)
ORDERS = (-12, -6, 6, 12)


@pytest.fixture(scope="module")
def lrmpc():
    return MicrogridTubeController("lrmpc", P)


def vertex_models():
    """The nominal model, then the 8 vertices of the box."""
    yield true_model(P, Uncertainty(0.0, 0.0, 0.0))
    for unc in box_vertices_rel(BOX):
        yield true_model(P, unc)


def simulated_gain(A, B, K, order, omega, T_s, periods=40):
    """v_d + j v_q per unit of u_d + j u_q = exp(j h omega t), by simulation and DFT over
    whole periods of the steady state."""
    n = A.shape[0]
    steps_per_period = 2 * math.pi / (abs(order) * omega * T_s)
    # a window of whole periods that is also a whole number of samples: 60 Hz, 4 kHz,
    # h = 6: 11.11 samples per period, 9 periods = 100 samples
    n_win = 100 if abs(order) == 6 else 200
    assert abs(n_win / steps_per_period - round(n_win / steps_per_period)) < 1e-9
    AK = A + B @ K
    z = np.zeros(n)
    k_total = periods * n_win
    y = np.empty(k_total, dtype=complex)
    for k in range(k_total):
        ph = order * omega * T_s * k
        u = np.array([math.cos(ph), math.sin(ph)])
        y[k] = z[0] + 1j * z[1]
        z = AK @ z + B @ u
    k = np.arange(k_total - n_win, k_total)
    return complex(np.mean(y[k] * np.exp(-1j * order * omega * T_s * k)))


def test_orders_are_signed_multiples_of_the_ripple_order():
    assert compensated_orders(6, 2) == ORDERS
    assert compensated_orders(6, 1) == (-6, 6)
    with pytest.raises(ValueError, match="multiples"):
        compensated_orders(6, 0)
    with pytest.raises(ValueError, match="ripple_order"):
        compensated_orders(0, 2)


@pytest.mark.parametrize("order", ORDERS)
def test_sequence_gain_equals_the_simulated_steady_state(lrmpc, order):
    m, K = lrmpc.model, lrmpc.ancillary.K
    g = sequence_gain(m.A, m.B, K, order, P.omega_0, P.T_s)
    g_sim = simulated_gain(m.A, m.B, K, order, P.omega_0, P.T_s)
    assert abs(g - g_sim) <= 1e-6 * abs(g)


def test_sequence_gain_phase_holds_over_the_box(lrmpc):
    """Each update divides by the nominal g_h: what it really contracts by is g_true / g_h,
    whose phase must stay far from 90 degrees at every vertex (measured: <= 4 degrees)."""
    K = lrmpc.ancillary.K
    nominal, *vertices = list(vertex_models())
    for h in ORDERS:
        g0 = sequence_gain(nominal.A, nominal.B, K, h, P.omega_0, P.T_s)
        for m in vertices:
            ratio = sequence_gain(m.A, m.B, K, h, P.omega_0, P.T_s) / g0
            assert abs(math.degrees(np.angle(ratio))) < 10.0
            assert 0.7 < abs(ratio) < 1.4


def _cmul(a: complex) -> np.ndarray:
    """The real 2 x 2 matrix of multiplication by a on (re, im)."""
    return np.array([[a.real, -a.imag], [a.imag, a.real]])


def compensated_loop(A, B, K, gains, gamma, omega, T_s) -> np.ndarray:
    """One real LTI matrix of plant + K + resonators, in deviation coordinates (r = 0).

    With xi_h = c_h exp(j h theta_k), the update reads xi_h(k+1) = exp(j h omega T_s)
    (xi_h(k) + gamma / g_h e(k)), e = -v, and u = K z + sum_h xi_h."""
    n, orders = A.shape[0], sorted(gains)
    size = n + 2 * len(orders)
    M = np.zeros((size, size))
    M[:n, :n] = A + B @ K
    C = np.zeros((2, n))
    C[0, 0] = C[1, 1] = 1.0
    for i, h in enumerate(orders):
        rows = slice(n + 2 * i, n + 2 * i + 2)
        rot = complex(np.exp(1j * h * omega * T_s))
        M[:n, rows] = B
        M[rows, rows] = _cmul(rot)
        M[rows, :n] = -_cmul(rot * gamma / gains[h]) @ C
    return M


def test_the_compensated_loop_is_schur_at_every_vertex(lrmpc):
    cfg = lrmpc.config
    K = lrmpc.ancillary.K
    gains = lrmpc._harmonic_gains
    assert sorted(gains) == list(ORDERS)
    for m in vertex_models():
        M = compensated_loop(m.A, m.B, K, gains, cfg.harmonic_gain, P.omega_0, P.T_s)
        assert max(abs(np.linalg.eigvals(M))) < 1.0


def test_the_ripple_is_removed_on_the_linear_plant(lrmpc):
    """A periodic disturbance at +-6 and +-12 f on the (+10/+20/+10 %) vertex; the loop
    closed by K, with and without the compensator: the voltage ripple after 2000 steps."""
    m = true_model(P, Uncertainty(0.1, 0.2, 0.1))
    K = lrmpc.ancillary.K
    rng = np.random.default_rng(0)
    amp = {h: complex(*rng.normal(size=2)) * 5.0 for h in ORDERS}

    def ripple(with_compensation: bool) -> float:
        comp = HarmonicCompensator(lrmpc._harmonic_gains, 0.005, 50.0, P.T_s)
        z = np.zeros(6)
        out = []
        for k in range(3000):
            u = K @ z
            if with_compensation:
                u = u + comp.make_step(-z[:2], P.omega_0)
            d = sum(a * np.exp(1j * h * P.omega_0 * P.T_s * k) for h, a in amp.items())
            z = m.A @ z + m.B @ u
            z[:2] += np.array([d.real, d.imag])
            out.append(np.hypot(z[0], z[1]))
        return float(np.sqrt(np.mean(np.square(out[-500:]))))

    without, with_ = ripple(False), ripple(True)
    assert without > 5.0
    assert with_ < 0.02 * without


def test_the_input_stays_within_its_cap():
    comp = HarmonicCompensator({h: 2.0 + 0j for h in ORDERS}, 0.5, 10.0, P.T_s)
    rng = np.random.default_rng(1)
    for _ in range(500):
        u = comp.make_step(rng.normal(scale=1e3, size=2), P.omega_0)
        assert np.hypot(*u) <= 10.0 + 1e-9
    assert sum(abs(c) for c in comp.amplitudes.values()) <= 10.0 + 1e-9
    comp.reset()
    assert all(c == 0 for c in comp.amplitudes.values())


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gains": {}}, "gains"),
        ({"gains": {6: 0j}}, r"gains\[6\]"),
        ({"gain": 0.0}, "gain"),
        ({"gain": 1.0}, "gain"),
        ({"cap": -1.0}, "cap"),
        ({"cap": math.inf}, "cap"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    args = {"gains": {6: 1 + 0j}, "gain": 0.01, "cap": 10.0, "T_s": P.T_s} | kwargs
    with pytest.raises(ValueError, match=match):
        HarmonicCompensator(**args)


def test_bad_step_input_is_refused():
    comp = HarmonicCompensator({6: 1 + 0j}, 0.01, 10.0, P.T_s)
    with pytest.raises(ValueError, match="v_error"):
        comp.make_step(np.array([math.nan, 0.0]), P.omega_0)
    with pytest.raises(ValueError, match="omega"):
        comp.make_step(np.zeros(2), 0.0)


def test_sequence_gain_checks_its_arguments(lrmpc):
    m, K = lrmpc.model, lrmpc.ancillary.K
    with pytest.raises(ValueError, match="order"):
        sequence_gain(m.A, m.B, K, 0, P.omega_0, P.T_s)
    with pytest.raises(ValueError, match="A, B, K"):
        sequence_gain(m.A, m.B, K[:, :4], 6, P.omega_0, P.T_s)


@pytest.mark.parametrize(
    "setting, compensated",
    [
        ("lrmpc", {"lrmpc"}),
        ("tube", {"lrmpc", "rmpc"}),
        ("none", set()),
    ],
)
def test_which_controllers_add_the_ripple_input(setting, compensated):
    cfg = TubeControllerConfig(harmonic_compensation=setting)
    for kind in ("mpc", "rmpc", "lrmpc"):
        c = MicrogridTubeController(kind, P, cfg)
        assert (c.harmonic_cap > 0) == (kind in compensated)
        # the QP plans inside U shrunk by the cap: the sum stays inside U
        u_plan = c.u_set.f.max() / math.cos(math.pi / cfg.u_polygon_sides)
        assert u_plan == pytest.approx(P.u_max - c.harmonic_cap / math.cos(math.pi / 8), rel=1e-12)


def test_an_unknown_setting_is_refused():
    with pytest.raises(ValueError, match="harmonic_compensation"):
        TubeControllerConfig(harmonic_compensation="all")
    with pytest.raises(ValueError, match="harmonic_gain"):
        TubeControllerConfig(harmonic_gain=1.5)


def test_the_ripple_input_is_part_of_the_command(lrmpc):
    """u = u_MPC + u_h: the same controller with the compensation off gives u - u_h."""
    off = MicrogridTubeController("lrmpc", P, TubeControllerConfig(harmonic_compensation="none"))
    on = MicrogridTubeController("lrmpc", P)
    x = np.array([P.v_peak - 3.0, 2.0, 10.0, 5.0])
    inp = ControllerInput(0, 0.0, x, np.array([5.0, 1.0]), np.array([P.v_peak, 0.0]), None, None)
    out_on = on.make_step(inp)
    u_h = out_on.extra["u_harmonic"]
    assert np.hypot(*u_h) > 0
    # the first step of both plans from the same state; the input set differs by the cap,
    # which moves the terminal set and the plan by ~0.01 V (u_h is ~0.01 V at step 0 too)
    out_off = off.make_step(inp)
    np.testing.assert_allclose(out_on.u - u_h, out_off.u, atol=0.05)
    # u_h is the compensator's answer to e = r - v of this step
    replay = HarmonicCompensator(on._harmonic_gains, 0.005, 0.1 * P.v_peak, P.T_s)
    np.testing.assert_array_equal(replay.make_step(inp.r - x[:2], P.omega_0), u_h)
