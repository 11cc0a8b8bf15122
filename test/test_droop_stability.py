"""Small-signal stability of the droop on Table I's network (the reason for R_v).

A linear model written here (not the simulator's): ideal voltage sources
v_k = (V_n - n_k Q_f,k) e^{j delta_k} - R_v,k i_k behind the lines (R-L, 13.8 kV side referred
to 600 V) to the load bus (shunt capacitor), droop delta_k' = -2 pi m_k P_f,k, first-order
10 Hz filters on P, Q; linearised at no load. Its eigenvalues say that eq. (droop) with
Table I's gains is unstable on this network, and that the shipped virtual resistance makes it
stable. The simulator with (almost) ideal sources reproduces the unstable mode's growth rate
and frequency.
"""

import copy
import math

import numpy as np
import pytest
import yaml

from droop_node.config import droop_config
from droop_node.droop import DroopConfig, DroopController
from lrmpc_ros.common.config_paths import scenario_path
from lrmpc_ros.common.dg import DGParameters
from plant_sim_node.scenario import parse_scenario
from plant_sim_node.simulator import make_simulator

W0 = 2 * math.pi * 60.0
V = 600.0 * math.sqrt(2 / 3)
R2 = (600 / 13800) ** 2
R_LINE, L_LINE = 0.35 * R2, 1.16 * R2 / W0
C_BUS = 10e3 / (600.0**2 * W0)
ZB = 0.12


def droop_eigenvalues(m, n, rv=(0.0, 0.0), x_extra=0.0, wc=2 * math.pi * 10.0):
    """Eigenvalues (|imag| < 1500 1/s, the zero common-angle mode removed) of two ideal-source
    droop DGs on identical lines; m [Hz/W], n [V/var], rv [ohm], x_extra [ohm] per line."""
    J, I2 = np.array([[0.0, -1.0], [1.0, 0.0]]), np.eye(2)
    L = L_LINE + x_extra / W0
    A = np.zeros((12, 12))  # i1, i2, v_b, delta (2), P_f (2), Q_f (2)
    for k in range(2):
        s = slice(2 * k, 2 * k + 2)
        A[s, s] = -((R_LINE + rv[k]) / L) * I2 - W0 * J
        A[s, 4:6] = -I2 / L
        A[s, 6 + k] = np.array([0.0, V]) / L  # j V d(delta)
        A[s, 10 + k] = np.array([-n[k], 0.0]) / L  # dV = -n dQ_f
        A[6 + k, 8 + k] = -2 * math.pi * m[k]
        A[8 + k, 8 + k] = A[10 + k, 10 + k] = -wc
        A[8 + k, 2 * k] = wc * 1.5 * V  # dP = 1.5 V di_d
        A[10 + k, 2 * k + 1] = -wc * 1.5 * V  # dQ = -1.5 V di_q
    A[4:6, 4:6] = -W0 * J
    A[4:6, 0:2] = A[4:6, 2:4] = I2 / C_BUS
    ev = np.linalg.eigvals(A)
    ev = ev[(np.abs(ev.imag) < 1500) & (np.abs(ev) > 0.5)]  # drop the common-angle mode
    return ev[np.argsort(-ev.real)]


def _table1():
    p = DGParameters()
    c1, c2 = droop_config("dg1", p), droop_config("dg2", p)
    return c1, c2


def test_paper_droop_is_unstable_on_table1_network_and_rv_stabilises_it():
    c1, c2 = _table1()
    m = (c1.m_hz_per_w, c2.m_hz_per_w)
    n = (c1.n_v_per_var, c2.n_v_per_var)
    ev = droop_eigenvalues(m, (0.0, 0.0))
    assert ev[0].real == pytest.approx(27.2, abs=1.0)  # 27 +- j222 1/s: 35 Hz, growing
    assert abs(ev[0].imag) == pytest.approx(222.0, abs=5.0)
    assert droop_eigenvalues(m, n)[0].real > 50  # Q-V droop (kV/MVAr reading) makes it worse
    assert droop_eigenvalues(m, (0.5e-6, 0.87e-6))[0].real > 20  # literal n: negligible
    # shipped virtual resistances (0.15 pu m_i / m_1): every mode damped
    rv = (c1.virtual_resistance_pu * ZB, c2.virtual_resistance_pu * ZB)
    assert rv == pytest.approx((0.018, 0.027))
    ev = droop_eigenvalues(m, n, rv)
    assert ev[0].real < -5 and np.min(-ev.real / np.abs(ev)) > 0.2  # -10.4 +- j46.5
    # a 6 % transformer leakage would stabilise the ideal sources too (but see docs: the inner
    # voltage controllers are unstable with it)
    assert droop_eigenvalues(m, (0.0, 0.0), x_extra=0.06 * ZB)[0].real < -10
    # a third of the gain (the "per pu of 3 MW" reading) would be stable without R_v
    assert droop_eigenvalues((m[0] / 3, m[1] / 3), (0.0, 0.0))[0].real < -10


def test_simulator_reproduces_the_unstable_mode():
    d = yaml.safe_load(scenario_path("two-dg-droop").read_text())
    d = copy.deepcopy(d)
    d["loads"] = []
    d["duration"] = 0.25
    d["measurement_noise"] = {"variance": 0.0}
    for g in ("dg1", "dg2"):  # (almost) ideal voltage sources: a tiny LC filter
        d["dgs"][g] = {"parameters": {"L_f": 1e-7, "C_f": 1e-7, "R_f": 1e-5}, "uncertainty": None}
    sim = make_simulator(parse_scenario(d))
    c1, c2 = _table1()
    droops = {
        g: DroopController(DroopConfig(m=c.m, n=0.0))
        for g, c in zip(sim.dg_names, (c1, c2), strict=True)
    }
    u = sim.u_prev
    while not sim.done:
        meas = sim.measure()
        f = {g: droops[g].make_step(meas[g].v_dq, meas[g].i_o_dq).f_hz for g in sim.dg_names}
        if 20 <= sim.k < 24:
            f["dg1"] += 0.05  # a small angle kick
        sim.make_step(u, frequencies=f)
    p = sim.log.p["dg1"] - sim.log.p["dg2"]
    t = sim.log.t
    env = np.array([np.max(np.abs(p[i : i + 100])) for i in range(200, 1000, 100)])
    growth = np.polyfit(t[200:1000:100] + 0.0125, np.log(env), 1)[0]
    seg = p[400:1000] - p[400:1000].mean()
    spec = np.abs(np.fft.rfft(seg * np.hanning(seg.size)))
    f_osc = np.fft.rfftfreq(seg.size, sim.T_s)[np.argmax(spec)]
    ev = droop_eigenvalues((c1.m_hz_per_w, c2.m_hz_per_w), (0.0, 0.0))[0]
    assert growth == pytest.approx(ev.real, rel=0.2)
    assert f_osc == pytest.approx(abs(ev.imag) / (2 * math.pi), abs=3.5)  # 6.7 Hz resolution
