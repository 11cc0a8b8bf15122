"""Multi-DG plant (a network scenario: rotating DG frames) against independent references.

* 1 DG on the network path equals the single-DG simulator (at f_0, and at another frequency
  against a single-DG simulator whose f_0 is that frequency);
* 2 DGs: the steady state equals an independent phasor (nodal) solution of the same circuit,
  at f_0 and at an off-nominal common frequency;
* 2 DGs at different, changing frequencies with dithered commands and a load switched inside
  a period: an abc simulation (solve_ivp, written here from the ratings) matches;
* API and schema validation.
"""

import copy
import math

import numpy as np
import pytest
from reference.helpers import CPL, HARM, RL, LQRLoop
from scipy.integrate import solve_ivp

from plant_sim_node.scenario import parse_scenario
from plant_sim_node.simulator import make_simulator
from plant_sim_node.transforms import inv_park

F0 = 60.0
W0 = 2 * math.pi * F0
V_LL = 600.0
V_PEAK = V_LL * math.sqrt(2 / 3)
RATIO2 = (600.0 / 13800.0) ** 2


def one_dg(loads, network, f0=F0, duration=0.04, initial="steady_state"):
    d = dict(
        name="t",
        duration=duration,
        dgs={"dg1": {"parameters": {"f_0": f0}, "initial_state": initial}},
        loads=loads,
        measurement_noise={"variance": 0.0},
    )
    if network:
        d["network"] = {}
    return parse_scenario(d)


TWO = dict(
    name="two",
    duration=0.02,
    dgs={
        "dg1": {},
        "dg2": {
            "reference": {"v_d": 485.0, "v_q": 3.0},
            "uncertainty": {"dR_rel": -0.1, "dL_rel": 0.1, "dC_rel": 0.05},
        },
    },
    network={
        "buses": {"pcc": {"shunt_Q": 10e3, "shunt_P": 2e3}},
        "lines": [
            {"name": "l1", "from": "dg1", "to": "pcc", "R": 0.35, "X": 1.16},
            {"name": "l2", "from": "pcc", "to": "dg2", "R": 0.5, "X": 1.6},  # reversed direction
        ],
    },
    loads=[
        {
            "name": "z1",
            "type": "constant_impedance",
            "bus": "pcc",
            "t_on": 0.0,
            "S": 340e3,
            "pf": 0.9,
        },
        {
            "name": "z2",
            "type": "constant_impedance",
            "bus": "pcc",
            "t_on": 0.0051,
            "S": 200e3,
            "pf": 0.8,
        },
        {
            "name": "z3",
            "type": "constant_impedance",
            "bus": "dg2",
            "t_on": 0.0,
            "S": 50e3,
            "pf": 0.95,
        },
    ],
    measurement_noise={"variance": 0.0},
)


def two_dg(**changes):
    d = copy.deepcopy(TWO)
    d.update(changes)
    return parse_scenario(d)


def run_lqr(sim, freqs=None):
    ctl = {g: LQRLoop(sim.nominal_params[g], sim.u_prev[g], sim.reference[g]) for g in sim.dg_names}
    while not sim.done:
        m = sim.measure()
        u = {g: ctl[g](sim.k, m[g].x, m[g].i_o_dq) for g in sim.dg_names}
        if freqs is None:
            sim.make_step(u)
        else:
            sim.make_step(u, frequencies=freqs)


# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("loads", [[RL], [RL, HARM], [RL, HARM, CPL]], ids=["rl", "harm", "cpl"])
def test_one_dg_network_equals_single_dg_simulator(loads):
    a = make_simulator(one_dg(loads, False))
    b = make_simulator(one_dg(loads, True))
    assert not a.frames.rotating and b.frames.rotating
    assert np.allclose(a.u_prev["dg1"], b.u_prev["dg1"], rtol=1e-13)
    run_lqr(a)
    run_lqr(b)
    for name in ("x", "i_o", "measured", "u_applied"):
        xa, xb = getattr(a.log, name)["dg1"], getattr(b.log, name)["dg1"]
        assert np.max(np.abs(xa - xb)) < 1e-10 * V_PEAK, name
    assert np.max(np.abs(a.log.v_abc["dg1"] - b.log.v_abc["dg1"])) < 1e-10 * V_PEAK
    assert np.max(np.abs(a.log.i_o_dq_fine["dg1"] - b.log.i_o_dq_fine["dg1"])) < 1e-9
    assert np.allclose(b.log.frequency["dg1"], F0) and np.all(b.log.delta["dg1"] == 0)


def _refit_for_frequency(ld, f):
    """The same physical R-L at frequency f: a single-DG simulator with f_0 = f sizes L by X/w."""
    ld = dict(ld)
    Z = V_LL**2 / ld["S"]
    R, X = Z * ld["pf"], Z * math.sqrt(1 - ld["pf"] ** 2)
    Xf = X * f / F0
    Zf = math.hypot(R, Xf)
    ld["S"], ld["pf"] = V_LL**2 / Zf, R / Zf
    return ld


def test_one_dg_at_another_frequency_equals_single_dg_simulator_at_that_f0():
    f1 = 59.7
    ref = make_simulator(
        one_dg([_refit_for_frequency(RL, f1)], False, f0=f1, duration=0.06, initial="zero")
    )
    sim = make_simulator(one_dg([RL], True, duration=0.06, initial="zero"))
    p = ref.nominal_params["dg1"]  # the same controller (model at 59.7 Hz) in both
    ca, cb = LQRLoop(p, ref.u_prev["dg1"]), LQRLoop(p, sim.u_prev["dg1"])
    while not ref.done:
        ma, mb = ref.measure()["dg1"], sim.measure()["dg1"]
        assert mb.theta == pytest.approx(ma.theta, abs=1e-9)
        ref.make_step({"dg1": ca(ref.k, ma.x, ma.i_o_dq)})
        sim.make_step({"dg1": cb(sim.k, mb.x, mb.i_o_dq)}, frequencies={"dg1": f1})
    # own-frame dq data, fine grid and abc waveforms: exact up to the (dw T_s)^3 truncation
    assert np.max(np.abs(ref.log.x["dg1"] - sim.log.x["dg1"])) < 1e-8 * V_PEAK
    assert np.max(np.abs(ref.log.v_dq_fine["dg1"] - sim.log.v_dq_fine["dg1"])) < 1e-8 * V_PEAK
    assert np.max(np.abs(ref.log.v_abc["dg1"] - sim.log.v_abc["dg1"])) < 1e-8 * V_PEAK
    assert np.max(np.abs(ref.log.i_o_abc["dg1"] - sim.log.i_o_abc["dg1"])) < 1e-6
    assert sim.log.delta["dg1"][-1] == pytest.approx(
        (2 * math.pi * (f1 - F0) * (sim.k - 1) * sim.T_s + math.pi) % (2 * math.pi) - math.pi
    )


def test_other_frequency_cpl_steady_state_and_harmonic_staircase():
    f1 = 59.7
    for loads, tol_end in (([RL, CPL], 1e-6), ([RL, HARM], None)):
        ref = make_simulator(
            one_dg(
                [_refit_for_frequency(ld, f1) if ld is RL else ld for ld in loads],
                False,
                f0=f1,
                duration=0.1,
                initial="zero",
            )
        )
        sim = make_simulator(one_dg(loads, True, duration=0.1, initial="zero"))
        p = ref.nominal_params["dg1"]
        ca, cb = LQRLoop(p, ref.u_prev["dg1"]), LQRLoop(p, sim.u_prev["dg1"])
        while not ref.done:
            ma, mb = ref.measure()["dg1"], sim.measure()["dg1"]
            ref.make_step({"dg1": ca(ref.k, ma.x, ma.i_o_dq)})
            sim.make_step({"dg1": cb(sim.k, mb.x, mb.i_o_dq)}, frequencies={"dg1": f1})
        io_a, io_b = ref.log.i_o["dg1"], sim.log.i_o["dg1"]
        last = slice(-80, None)
        if tol_end is not None:  # CPL: the (1 + j dw tau) correction makes the steady state exact
            assert np.max(np.abs(io_a[last] - io_b[last])) < tol_end * np.max(np.abs(io_a))
        else:  # harmonic sources: phase staircase of +- h dw T_s / 2 -> ~1e-3 of the current
            err = np.max(np.abs(ref.log.i_o_dq_fine["dg1"] - sim.log.i_o_dq_fine["dg1"]))
            assert err < 1.5e-3 * np.max(np.abs(ref.log.i_o_dq_fine["dg1"]))


# ---------------------------------------------------------------------------------------
def _line_z(R, X, w):
    return complex(R * RATIO2, X * RATIO2 * w / W0)


def phasor_solution(sc, sim, w, emf):
    """Independent nodal solution at angular frequency w of the circuit of TWO: inverter EMFs
    emf[dg] (each in its own frame; both frames at w, aligned at t = 0) behind R_f + jwL_f,
    C_f at the terminal, lines to the bus, bus shunt C and G, R-L loads. Returns the node
    voltages and the line currents."""
    names = ["dg1", "dg2", "pcc"]
    idx = {n: i for i, n in enumerate(names)}
    Y = np.zeros((3, 3), dtype=complex)
    Inj = np.zeros(3, dtype=complex)
    for g in ("dg1", "dg2"):
        p = sim.true_params[g]
        yf = 1 / complex(p.R_f, w * p.L_f)
        Y[idx[g], idx[g]] += yf + 1j * w * p.C_f
        Inj[idx[g]] += yf * emf[g]
    bus = sc.network.buses["pcc"]
    Y[2, 2] += (bus.shunt_P + 1j * bus.shunt_Q * w / W0) / V_LL**2
    for ln in sc.network.lines:
        y = 1 / _line_z(ln.R, ln.X, w)
        a, b = idx[ln.from_bus], idx[ln.to_bus]
        Y[a, a] += y
        Y[b, b] += y
        Y[a, b] -= y
        Y[b, a] -= y
    for ld in sc.loads:
        if ld.t_on > 0:
            continue
        Z = V_LL**2 / ld.S
        z = complex(Z * ld.pf, Z * math.sqrt(1 - ld.pf**2) * w / W0)
        Y[idx[ld.bus], idx[ld.bus]] += 1 / z
    V = np.linalg.solve(Y, Inj)
    lines = {
        ln.name: (V[idx[ln.from_bus]] - V[idx[ln.to_bus]]) / _line_z(ln.R, ln.X, w)
        for ln in sc.network.lines
    }
    return dict(zip(names, V, strict=True)), lines


def test_two_dg_initial_state_is_the_phasor_steady_state():
    sc = two_dg(loads=[ld for ld in TWO["loads"] if ld["t_on"] == 0.0])
    sim = make_simulator(sc)
    emf = {g: complex(*sim.u_prev[g]) for g in sim.dg_names}
    V, lines = phasor_solution(sc, sim, W0, emf)
    for g in sim.dg_names:  # the terminal voltages come out at the references
        assert abs(V[g] - complex(*sim.reference[g])) < 1e-9 * V_PEAK
    assert abs(V["pcc"] - complex(*sim.bus_voltage("pcc"))) < 1e-9 * V_PEAK
    net = sim.network
    for name, i in lines.items():
        assert abs(i - complex(*sim._z[net.slices[f"{name}.i"]])) < 1e-9 * abs(i)
    # and it is an equilibrium: holding the inverter voltages keeps every state
    u = sim.u_prev
    y0 = sim.outputs()
    while not sim.done:
        sim.make_step(u)
    assert np.max(np.abs(sim.outputs() - y0)) < 1e-8 * V_PEAK
    # DG output current = its line current (dg2's line is oriented pcc -> dg2) + local load
    i2 = sim.log.i_o["dg2"][-1]
    z3 = complex(*sim._z[net.slices["z3.i"]])
    assert complex(*i2) == pytest.approx(-lines["l2"] + z3, abs=1e-6)


def test_two_dg_at_a_common_off_nominal_frequency_matches_the_phasor_solution():
    f = 59.8
    w = 2 * math.pi * f
    sc = two_dg(loads=[ld for ld in TWO["loads"] if ld["t_on"] == 0.0])
    sim = make_simulator(sc)
    emf = {"dg1": 520.0 + 30.0j, "dg2": 515.0 + 25.0j}
    V, lines = phasor_solution(sc, sim, w, emf)
    # the steady state at f, written in the simulator's layout (all frames aligned at t = 0)
    net = sim.network
    z = np.zeros(net.n)

    def put(key, c):
        z[net.slices[key]] = (c.real, c.imag)

    for g in sim.dg_names:
        p = sim.true_params[g]
        put(f"{g}.v", V[g])
        put(f"{g}.i_f", (emf[g] - V[g]) / complex(p.R_f, w * p.L_f))
    put("pcc.v", V["pcc"])
    for name, i in lines.items():
        put(f"{name}.i", i)
    for ld in sc.loads:
        Z = V_LL**2 / ld.S
        put(f"{ld.name}.i", V[ld.bus] / complex(Z * ld.pf, Z * math.sqrt(1 - ld.pf**2) * w / W0))
    sim._z = z
    sim._meas_cache = None
    u = {g: np.array([emf[g].real, emf[g].imag]) for g in sim.dg_names}
    sim._U_prev = np.concatenate([u["dg1"], u["dg2"]])
    while not sim.done:
        sim.make_step(u, frequencies={"dg1": f, "dg2": f})
    # in the DGs' own frames (rotating at f) every quantity is constant and equals the phasor
    for g in sim.dg_names:
        x = sim.log.x[g]
        assert np.max(np.abs(x[:, 0] + 1j * x[:, 1] - V[g])) < 1e-8 * V_PEAK
        p_exp = (
            1.5
            * (
                V[g]
                * np.conj(
                    (emf[g] - V[g]) / complex(sim.true_params[g].R_f, w * sim.true_params[g].L_f)
                    - 1j * w * sim.true_params[g].C_f * V[g]
                )
            ).real
        )
        assert sim.log.p[g] == pytest.approx(np.full(sim.k, p_exp), rel=1e-7)
    assert np.allclose(sim.log.frequency["dg1"], f)
    # the bus voltage rotates at f - f_0 in the common frame (the PLL's lock: closed-loop tests)
    vb = sim.log.bus_v_dq["pcc"]
    ang = np.unwrap(np.arctan2(vb[:, 1], vb[:, 0]))
    assert np.polyfit(sim.log.t, ang, 1)[0] == pytest.approx(w - W0, rel=1e-8)
    assert sim.log.bus_voltage["pcc"] == pytest.approx(np.full(sim.k, abs(V["pcc"])), rel=1e-8)
    assert sim.log.bus_frequency["pcc"][-1] < F0 - 0.05  # on its way from f_0 to f


# ---------------------------------------------------------------------------------------
class AbcNetwork:
    """Per-phase circuit of TWO, from the ratings (nothing of the simulator's network)."""

    def __init__(self, sc, sim):
        self.sc = sc
        self.dgs = list(sim.dg_names)
        self.p = {g: sim.true_params[g] for g in self.dgs}
        self.lines = [
            (ln.name, ln.from_bus, ln.to_bus, ln.R * RATIO2, ln.X * RATIO2 / W0)
            for ln in sc.network.lines
        ]
        bus = sc.network.buses["pcc"]
        self.Cb = bus.shunt_Q / (V_LL**2 * W0)
        self.Gb = bus.shunt_P / V_LL**2
        self.loads = []
        for ld in sc.loads:
            Z = V_LL**2 / ld.S
            self.loads.append(
                (ld.name, ld.bus, ld.t_on, Z * ld.pf, Z * math.sqrt(1 - ld.pf**2) / W0)
            )
        names = [f"{g}.v" for g in self.dgs] + [f"{g}.i_f" for g in self.dgs] + ["pcc.v"]
        names += [f"{n}.i" for n, *_ in self.lines] + [f"{n}.i" for n, *_ in self.loads]
        self.idx = {n: slice(3 * i, 3 * i + 3) for i, n in enumerate(names)}
        self.n = 3 * len(names)

    def rhs(self, t, y, u_dq, delta0, dw, t0, on):
        d = {k: y[s] for k, s in self.idx.items()}
        dy = np.zeros_like(y)
        out = {n: np.zeros(3) for n in self.dgs + ["pcc"]}  # current leaving each node into lines
        for name, a, b, R, L in self.lines:
            i = d[f"{name}.i"]
            dy[self.idx[f"{name}.i"]] = (d[f"{a}.v"] - d[f"{b}.v"] - R * i) / L
            out[a] += i
            out[b] -= i
        for name, bus, _t_on, R, L in self.loads:
            i = d[f"{name}.i"]
            if on[name]:
                dy[self.idx[f"{name}.i"]] = (d[f"{bus}.v"] - R * i) / L
                out[bus] += i
        for j, g in enumerate(self.dgs):
            p = self.p[g]
            th = W0 * t + delta0[j] + dw[j] * (t - t0)
            u = inv_park(u_dq[j][0], u_dq[j][1], th)
            dy[self.idx[f"{g}.v"]] = (d[f"{g}.i_f"] - out[g]) / p.C_f
            dy[self.idx[f"{g}.i_f"]] = (u - p.R_f * d[f"{g}.i_f"] - d[f"{g}.v"]) / p.L_f
        dy[self.idx["pcc.v"]] = (-out["pcc"] - self.Gb * d["pcc.v"]) / self.Cb
        return dy


def test_two_dg_different_frequencies_against_abc_reference():
    sc = two_dg()
    sim = make_simulator(sc)
    ref = AbcNetwork(sc, sim)
    # initial abc state: the simulator's t = 0 state (common frame = abc at theta = 0)
    y = np.zeros(ref.n)
    net = sim.network
    for key in ref.idx:
        sl = net.slices[key]
        y[ref.idx[key]] = inv_park(sim._z[sl][0], sim._z[sl][1], 0.0)
    rng = np.random.default_rng(3)
    K = sim.n_steps
    u0 = sim.u_prev
    cmds = [{g: u0[g] + rng.uniform(-20, 20, 2) for g in sim.dg_names} for _ in range(K)]
    freqs = [
        {"dg1": 60.3 if k < K // 2 else 59.8, "dg2": 59.7 if k < K // 2 else 60.2} for k in range(K)
    ]
    for k in range(K):
        sim.make_step(cmds[k], frequencies=freqs[k])
    T, d_dl = sim.T_s, sim.true_params["dg1"].delay
    h = sim.h_fine
    t_fine = np.arange(K * sim.substeps) * h
    ys = np.zeros((ref.n, t_fine.size))
    delta = np.zeros(2)
    prev = [u0[g] for g in sim.dg_names]
    on = {name: t_on == 0.0 for name, _b, t_on, *_ in ref.loads}
    switch = {name: t_on for name, _b, t_on, *_ in ref.loads if t_on > 0}
    for k in range(K):
        tk = k * T
        dw = [2 * math.pi * (freqs[k][g] - F0) for g in sim.dg_names]
        new = [cmds[k][g] for g in sim.dg_names]
        cuts = sorted({tk, tk + d_dl, tk + T} | {t for t in switch.values() if tk < t < tk + T})
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            for name, t_on in switch.items():
                if abs(a - t_on) < 1e-12:
                    on[name] = True
            u = new if a >= tk + d_dl - 1e-12 else prev
            sel = (t_fine >= a - 1e-12) & (t_fine < b - 1e-12)
            sol = solve_ivp(
                ref.rhs,
                (a, b),
                y,
                method="DOP853",
                rtol=1e-11,
                atol=1e-9,
                t_eval=np.concatenate([t_fine[sel], [b]]),
                args=(u, delta, dw, tk, on),
            )
            ys[:, sel] = sol.y[:, :-1]
            y = sol.y[:, -1]
        delta = delta + np.array(dw) * T
        prev = new
    err_v = max(np.max(np.abs(sim.log.v_abc[g] - ys[ref.idx[f"{g}.v"]])) for g in sim.dg_names)
    err_b = np.max(np.abs(sim.log.bus_v_abc["pcc"] - ys[ref.idx["pcc.v"]]))
    i_ref = ys[ref.idx["l1.i"]]
    err_i = np.max(np.abs(sim.log.i_o_abc["dg1"] - i_ref)) / np.max(np.abs(i_ref))
    assert err_v < 1e-7 * V_PEAK and err_b < 1e-7 * V_PEAK and err_i < 1e-7
    # the frames really moved apart: 2 pi (0.6 Hz) (K/2) T_s - the swing back
    assert abs(sim.delta["dg1"] - sim.delta["dg2"]) > 1e-3


# ---------------------------------------------------------------------------------------
def test_api_frequencies_measurement_and_log():
    sim = make_simulator(two_dg())
    assert sim.dg_names == ("dg1", "dg2") and sim.bus_names == ("pcc",)
    assert sim.frequencies == {"dg1": 60.0, "dg2": 60.0}
    m = sim.measure()
    for g in sim.dg_names:
        me = m[g]
        assert me.p == pytest.approx(1.5 * float(me.v_dq @ me.i_o_dq))
        assert me.q == pytest.approx(1.5 * (me.v_dq[1] * me.i_o_dq[0] - me.v_dq[0] * me.i_o_dq[1]))
    u = sim.u_prev
    for bad, match in (
        ({"dg1": float("nan")}, "dg1"),
        ({"dg3": 60.0}, "dg3"),
        ({"dg2": 10.0}, "dg2"),
        ({"dg1": "x"}, "dg1"),
    ):
        with pytest.raises(ValueError, match=match):
            sim.make_step(u, frequencies=bad)
    assert sim.k == 0
    sim.make_step(u, frequencies={"dg1": 60.5})  # dg2 keeps 60
    sim.make_step(u)  # frequencies persist
    assert sim.frequencies == {"dg1": 60.5, "dg2": 60.0}
    assert sim.delta["dg1"] == pytest.approx(2 * 2 * math.pi * 0.5 * sim.T_s)
    assert sim.measure()["dg1"].theta == pytest.approx(W0 * sim.t + sim.delta["dg1"])
    lg = sim.log
    assert lg.frequency["dg1"].tolist() == [60.5, 60.5] and lg.frequency["dg2"].tolist() == [60, 60]
    assert lg.p["dg1"].shape == (2,) and lg.bus_voltage["pcc"].shape == (2,)
    assert lg.bus_v_abc["pcc"].shape == (3, 2 * sim.substeps)
    assert lg.bus_frequency["pcc"][0] == pytest.approx(60.0)
    arrs = lg.as_arrays()
    assert {"dg1/frequency", "dg2/p", "pcc/bus_voltage", "pcc/bus_v_abc"} <= set(arrs)
    # the single-DG simulator accepts f_0 only
    single = make_simulator(one_dg([RL], False))
    single.make_step(single.u_prev, frequencies={"dg1": 60.0})
    with pytest.raises(ValueError, match="network"):
        single.make_step(single.u_prev, frequencies={"dg1": 59.0})


def test_impedance_reading_and_transformer():
    sim = make_simulator(two_dg())
    l1 = sim.network.lines[0]
    assert l1.R == pytest.approx(0.35 * RATIO2) and l1.R * 1e3 == pytest.approx(0.6616, rel=1e-3)
    assert W0 * l1.L * 1e3 == pytest.approx(2.193, rel=1e-3)  # 0.018 pu of 0.12 ohm
    assert sim.network.bus_C["pcc"] == pytest.approx(10e3 / (V_LL**2 * W0))
    d = copy.deepcopy(TWO)
    d["network"]["transformer"] = {"R_pu": 0.01, "X_pu": 0.06}
    d["network"]["lines"][0]["side"] = "lv"
    sim = make_simulator(parse_scenario(d))
    l1, l2 = sim.network.lines
    assert l1.R == pytest.approx(0.35 + 0.01 * 0.12)
    assert W0 * l2.L == pytest.approx(1.6 * RATIO2 + 0.06 * 0.12)


@pytest.mark.parametrize(
    "change, key",
    [
        (lambda d: d["network"]["lines"][0].update({"to": "dg1"}), "network.lines[0].to"),
        (lambda d: d["network"]["lines"][0].update({"to": "nowhere"}), "network.lines[0].to"),
        (lambda d: d["network"]["lines"][0].update({"X": 0}), "network.lines[0].X"),
        (lambda d: d["network"]["lines"][0].update({"side": "mv"}), "network.lines[0].side"),
        (lambda d: d["network"]["lines"][0].update({"name": "l2"}), "network.lines[1].name"),
        (lambda d: d["network"]["buses"].update({"dg1": {}}), "network.buses.dg1"),
        (lambda d: d["network"]["buses"].update({"b2": {}}), "network.buses.b2"),
        (lambda d: d["network"]["buses"]["pcc"].update({"C": 1e-6}), "network.buses.pcc.C"),
        (lambda d: d["network"].update({"pll": {"bandwidth_hz": -1}}), "network.pll.bandwidth_hz"),
        (lambda d: d["network"].update({"transformer": {"X": 1}}), "network.transformer.X"),
        (lambda d: d["network"].update({"extra": 1}), "network.extra"),
        (lambda d: d["loads"][0].update({"bus": "b9"}), "loads[0].bus"),
        (lambda d: d["dgs"]["dg2"].update({"initial_state": "zero"}), "dgs"),
    ],
)
def test_network_schema_validation(change, key):
    d = copy.deepcopy(TWO)
    change(d)
    with pytest.raises(ValueError) as e:
        parse_scenario(d, source="net.yaml")
    assert str(e.value).startswith("net.yaml: ") and key in str(e.value), str(e.value)


@pytest.mark.parametrize(("droop", "key"), [({"gain": 1}, "gain"), ({"m": "x"}, "m")])
def test_bad_droop_settings_are_refused_before_a_run(droop, key):
    """The plant keeps a DG's droop section as given; the orchestrator checks it against
    the droop core before anything runs, naming the file, the DG and the key."""
    from lrmpc_ros.apps.orchestrator.settings import droop_configs

    d = copy.deepcopy(TWO)
    d["dgs"]["dg1"]["droop"] = droop
    sc = parse_scenario(d, source="net.yaml")
    with pytest.raises(ValueError) as e:
        droop_configs(sc)
    msg = str(e.value)
    assert msg.startswith("net.yaml: dgs.dg1.droop: ") and key in msg, msg


def test_transformer_needs_a_single_line_per_dg():
    d = copy.deepcopy(TWO)
    d["network"]["lines"].append({"name": "l3", "from": "dg1", "to": "dg2", "X": 1.0})
    parse_scenario(d)  # fine without a transformer impedance
    d["network"]["transformer"] = {"X_pu": 0.05}
    with pytest.raises(ValueError, match="network.transformer"):
        parse_scenario(d)


@pytest.mark.parametrize("name, n_dg", [("two-dg-droop", 2), ("four-dg-droop", 4)])
def test_shipped_network_scenarios(name, n_dg):
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(name)
    assert len(sc.dg_names) == n_dg and sc.bus_names == ("pcc",)
    assert all(ld.bus == "pcc" for ld in sc.loads)
    assert all(ln.side == "hv" for ln in sc.network.lines)
    t0, t1 = sc.thd_window
    assert t1 == pytest.approx(sc.duration) and t0 >= max(sc.event_times()) + 0.2 - 1e-9
    assert (t1 - t0) * 60 == pytest.approx(round((t1 - t0) * 60)) and round((t1 - t0) * 60) % 3 == 0
    from lrmpc_ros.apps.orchestrator.settings import droop_configs

    configs = droop_configs(sc)
    for g in sc.dg_names:
        assert sc.dgs[g].droop["m"] > 0 and sc.dgs[g].droop["n"] > 0
        # the scenario gives the gains only; the virtual resistance follows config/droop.yaml's
        # rule, proportional to the frequency droop gain (docs/multi_dg.md)
        assert set(sc.dgs[g].droop) == {"m", "n"}
        assert configs[g].virtual_resistance_pu == pytest.approx(
            0.15 * sc.dgs[g].droop["m"] / sc.dgs["dg1"].droop["m"]
        )
    if name == "two-dg-droop":  # the paper's case
        assert [(sc.dgs[g].droop["m"], sc.dgs[g].droop["n"]) for g in sc.dg_names] == [
            (0.6, 0.5),
            (0.9, 0.87),
        ]
        assert [(ln.R, ln.X) for ln in sc.network.lines] == [(0.35, 1.16)] * 2
        z, cpl = sc.loads
        assert (z.S, z.pf, z.t_on, cpl.P, cpl.Q, cpl.t_on) == (340e3, 0.9, 0.35, 500e3, 0.0, 0.7)
        assert sc.thd_window == pytest.approx((0.9, 1.2))
