"""Test helpers: small scenarios, a simple delay-aware LQR loop, the abc initial state."""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import solve_discrete_are

from lrmpc_ros.model import delay_augmented_model, steady_state
from plant_sim_node.scenario import parse_scenario


def scenario(loads, duration=0.04, noise=0.0, dg=None, **extra):
    d = dict(
        name="test",
        duration=duration,
        dgs={"dg1": dg or {}},
        loads=loads,
        measurement_noise={"variance": noise},
    )
    d.update(extra)
    return parse_scenario(d)


RL = dict(name="z1", type="constant_impedance", bus="dg1", t_on=0.005, S=340e3, pf=0.9)
HARM = dict(name="nl1", type="harmonic", bus="dg1", t_on=0.01, orders=[5, 7, 11], thd=38.0)
CPL = dict(name="cpl1", type="constant_power", bus="dg1", t_on=0.015, P=500e3, Q=50e3)


class LQRLoop:
    """u_k = u_r(i_o) + K ([x; u_{k-1}] - z_r): LQR on the nominal delay-augmented model with
    feed-forward of the sampled load current (a plain, stable test controller)."""

    def __init__(self, p, u_init, v_ref=None):
        self.p = p
        self.M = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
        Q = np.diag([1, 1, 1e-3, 1e-3, 1e-4, 1e-4])
        R = np.eye(2) * 1e-3
        P = solve_discrete_are(self.M.A, self.M.B, Q, R)
        B = self.M.B
        self.K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ self.M.A)
        self.u_prev = np.array(u_init, dtype=float)
        self.v_ref = np.array([p.v_peak, 0.0] if v_ref is None else v_ref)

    def __call__(self, k, x, i_o):
        z_r, u_r = steady_state(self.M, self.v_ref, i_o)
        u = u_r + self.K @ (np.concatenate([x, self.u_prev]) - z_r)
        self.u_prev = u
        return u


def run_closed_loop(sim, ctl=None):
    p = sim.nominal_params["dg1"]
    ctl = ctl or LQRLoop(p, sim.u_prev["dg1"])
    while not sim.done:
        m = sim.measure()["dg1"]
        sim.make_step({"dg1": ctl(sim.k, m.x, m.i_o_dq)})
    return ctl


def abc_no_load_state(n, V, omega, C):
    """abc state at t = 0 of the no-load steady state at v = V cos(theta): v and i_f = C dv/dt."""
    ph = np.array([0.0, -2 * math.pi / 3, 2 * math.pi / 3])
    y0 = np.zeros(n)
    y0[0:3] = V * np.cos(ph)
    y0[3:6] = omega * C * V * np.cos(ph + math.pi / 2)
    return y0


def no_load_inverter_voltage(R, L, C, omega, V):
    """Inverter voltage (dq) holding v = V at no load: u = v + (R + j w L) (j w C v)."""
    i_f = 1j * omega * C * V
    u = V + complex(R, omega * L) * i_f
    return np.array([u.real, u.imag])
