"""Load models: rated power at nominal voltage, CPL guard, harmonic spectrum and sequences."""

import cmath
import math

import numpy as np
import pytest
from reference.helpers import CPL, RL, run_closed_loop, scenario

from lrmpc_ros.common import metrics
from lrmpc_ros.common.dg import DGParameters
from plant_sim_node.loads import ConstantPowerLoad, HarmonicLoad, dq_rotation_speed, power
from plant_sim_node.network import Network
from plant_sim_node.scenario import ConstantPowerSpec, HarmonicSpec, load_scenario
from plant_sim_node.simulator import make_simulator

P0 = DGParameters()
V = P0.v_peak
W = P0.omega_0
SCENARIOS = [
    "single-dg-harmonic",
    "single-dg-cpl",
    "table2-5-7-11-thd30.83",
    "table2-5-7-11-thd41.69",
    "table2-5-7-11-thd51.39",
    "table2-5-11-13-thd31.49",
    "table2-5-11-13-thd44.62",
    "table2-5-11-13-thd52.71",
    "table3-5-7-11-thd38",
]


def stamped_steady_power(sim, name, v=complex(V, 0.0)):
    """Steady state of the *stamped* load dynamics with the bus voltage held at v: P, Q."""
    net = sim.network
    A, _, _, C_out = net.continuous(frozenset({name}))
    sv = net.slices["dg1.v"]
    ld = [ld for ld in net.loads if ld.name == name][0]
    own = [net.slices[f"{name}.{s}"] for s in ld.state_names]
    idx = np.concatenate([np.arange(s.start, s.stop) for s in own]) if own else np.array([], int)
    x = np.zeros(net.n)
    x[sv] = (v.real, v.imag)
    if idx.size:
        vi = np.arange(sv.start, sv.stop)
        x[idx] = np.linalg.solve(A[np.ix_(idx, idx)], -A[np.ix_(idx, vi)] @ x[vi])
    i_o = C_out[4:6] @ x
    return power(v, complex(*i_o))


@pytest.mark.parametrize("topology", ["series", "parallel"])
@pytest.mark.parametrize("pf", [0.9, 0.8, 1.0])
def test_constant_impedance_draws_rating_at_nominal_voltage(topology, pf):
    ld = dict(RL, pf=pf, topology=topology, t_on=0.0)
    sim = make_simulator(scenario([ld], duration=0.001), seed=0)
    Pw, Q = stamped_steady_power(sim, "z1")
    S = 340e3
    assert Pw == pytest.approx(S * pf, rel=1e-9)
    assert Q == pytest.approx(S * math.sqrt(1 - pf * pf), rel=1e-9, abs=1e-6 * S)
    model = sim.loads[0]
    Pc, Qc = power(complex(V, 0), model.steady_current(complex(V, 0)))
    assert (Pc, Qc) == pytest.approx((Pw, Q), rel=1e-9, abs=1e-6)


def test_constant_impedance_and_cpl_in_closed_loop_steady_state():
    """In a settled closed loop the plant's true v, i_o give P = rating (to 1e-6)."""
    for ld, check in (
        (dict(RL, t_on=0.005), "z"),
        (dict(CPL, t_on=0.005), "p"),
    ):
        sim = make_simulator(scenario([ld], duration=0.06), seed=0)
        run_closed_loop(sim)
        x, i_o = sim.log.x["dg1"][-1], sim.log.i_o["dg1"][-1]
        v = complex(x[0], x[1])
        Pw, Q = power(v, complex(*i_o))
        assert abs(v) == pytest.approx(V, rel=0.02)
        if check == "z":  # constant impedance: P scales with |v|^2
            assert Pw * (V / abs(v)) ** 2 == pytest.approx(340e3 * 0.9, rel=1e-6)
            assert Q * (V / abs(v)) ** 2 == pytest.approx(340e3 * math.sqrt(1 - 0.81), rel=1e-6)
        else:  # constant power: independent of |v|
            assert Pw == pytest.approx(500e3, rel=1e-6)
            assert Q == pytest.approx(50e3, rel=1e-6)


def test_cpl_reference_and_low_voltage_guard():
    spec = ConstantPowerSpec(
        name="c", bus="dg1", t_on=0.0, t_off=None, P=500e3, Q=-80e3, tau=1e-3, v_min_pu=0.5
    )
    ld = ConstantPowerLoad(spec, V, W)
    for v in (complex(V, 0), cmath.rect(0.8 * V, 0.3), cmath.rect(0.5 * V, -1.0)):
        i = complex(*ld.nonlinear_ref(v.real, v.imag))
        assert power(v, i) == pytest.approx((500e3, -80e3), rel=1e-12)
    i_at_min = abs(complex(*ld.nonlinear_ref(0.5 * V, 0.0)))
    for mag in (0.49 * V, 0.2 * V, 1e-3):
        v = cmath.rect(mag, 0.7)
        i = complex(*ld.nonlinear_ref(v.real, v.imag))
        assert abs(i) == pytest.approx(i_at_min, rel=1e-12)  # constant current below v_min
        s = 1.5 * v * i.conjugate()
        assert cmath.phase(s) == pytest.approx(cmath.phase(complex(500e3, -80e3)), abs=1e-9)
    assert all(math.isfinite(c) for c in ld.nonlinear_ref(0.0, 0.0))
    # negative incremental resistance: more voltage, less current
    a = abs(complex(*ld.nonlinear_ref(V, 0)))
    b = abs(complex(*ld.nonlinear_ref(1.01 * V, 0)))
    assert b < a


@pytest.mark.parametrize("name", SCENARIOS)
def test_harmonic_load_current_thd_equals_target(name):
    sc = load_scenario(name)
    harm = [ld for ld in sc.loads if ld.type == "harmonic"]
    assert harm and harm[0].S1 == 100e3
    spec = harm[0]
    only = scenario(
        [
            dict(
                name="h",
                type="harmonic",
                bus="dg1",
                t_on=0.0,
                orders=list(spec.orders),
                thd=spec.thd,
                S1=spec.S1,
                pf=spec.pf,
            )
        ],
        duration=0.1,
    )
    sim = make_simulator(only, seed=0)
    u = sim.u_prev["dg1"]
    while not sim.done:
        sim.make_step({"dg1": u})
    r = metrics.current_thd(sim.log, "dg1", (0.05, 0.1))
    for p in range(3):
        assert r.per_phase[p] == pytest.approx(spec.thd, abs=1e-9)
    amp = r.spectrum[0]
    I1 = spec.S1 / (1.5 * V)
    assert amp[1] == pytest.approx(I1, rel=1e-12)
    w = np.array([1.0 / h for h in spec.orders])
    for h, wh in zip(spec.orders, w, strict=True):  # 1/h distribution
        assert amp[h] == pytest.approx(I1 * spec.thd / 100 * wh / np.linalg.norm(w), rel=1e-9)
    others = [h for h in range(2, 51) if h not in spec.orders]
    assert np.max(amp[others]) < 1e-9 * I1


def test_harmonic_sequences_and_dq_frequencies():
    sc = scenario(
        [dict(name="h", type="harmonic", bus="dg1", t_on=0.0, orders=[5, 7, 11, 13], thd=40.0)],
        duration=0.05,
    )
    sim = make_simulator(sc, seed=0)
    u = sim.u_prev["dg1"]
    while not sim.done:
        sim.make_step({"dg1": u})
    i_abc = sim.log.i_o_abc["dg1"][:, :2000]
    X = np.fft.rfft(i_abc, axis=1)  # 3 cycles: harmonic h at bin 3h
    for h, seq in ((1, +1), (5, -1), (7, +1), (11, -1), (13, +1)):
        rot = X[1, 3 * h] / X[0, 3 * h]  # phase b relative to a
        assert rot == pytest.approx(cmath.exp(-1j * seq * 2 * math.pi / 3), abs=1e-9)
    # in dq: 5th and 7th at 6 f0, 11th and 13th at 12 f0 (and a DC fundamental)
    idq = sim.log.i_o_dq_fine["dg1"][:2000]
    D = np.abs(np.fft.fft(idq[:, 0] + 1j * idq[:, 1])) / 2000
    f = np.fft.fftfreq(2000, sim.h_fine)
    peaks = set(np.round(f[D > 1e-6 * D.max()]).astype(int))
    assert peaks == {0, -360, 360, -720, 720}
    assert [dq_rotation_speed(h) for h in (5, 7, 11, 13)] == [-6, 6, -12, 12]


def test_rectifier_phase_pattern_is_the_six_pulse_series():
    orders = (5, 7, 11, 13)
    thd = 100 * math.sqrt(sum(1 / h**2 for h in orders))
    spec = HarmonicSpec(name="h", bus="dg1", t_on=0.0, t_off=None, orders=orders, thd=thd)
    ld = HarmonicLoad(spec, V, W)
    t = np.linspace(0, 1 / 60, 101)
    th = W * t
    series = (
        np.cos(th)
        - np.cos(5 * th) / 5
        + np.cos(7 * th) / 7
        - np.cos(11 * th) / 11
        + np.cos(13 * th) / 13
    )
    assert np.allclose(ld.abc_current(t)[0], ld.I1 * series, atol=1e-9 * ld.I1)


def test_harmonic_load_with_impedance_fundamental():
    spec = HarmonicSpec(
        name="h",
        bus="dg1",
        t_on=0.0,
        t_off=None,
        orders=(5, 7),
        thd=38.0,
        pf=0.95,
        fundamental="impedance",
    )
    ld = HarmonicLoad(spec, V, W)
    assert ld.current_thd == pytest.approx(38.0, rel=1e-12)
    net = Network({"dg1": P0}, [ld])
    assert set(ld.state_names) == {"w5", "w7", "i1"}
    i1 = ld.steady_current(complex(V, 0))
    assert power(complex(V, 0), i1) == pytest.approx(
        (95e3, 100e3 * math.sqrt(1 - 0.95**2)), rel=1e-9
    )
    A, *_ = net.continuous(frozenset({"h"}))
    assert np.any(A[net.slices["h.i1"], net.slices["dg1.v"]])
