"""Independent three-phase (abc) simulation of one DG with its loads, for tests only.

Paper eq. (1) per phase, with the loads written directly in abc from their ratings:

    C_f dv/dt = i_f - i_o,   L_f di_f/dt = u - R_f i_f - v,   i_o = sum of load currents

* constant impedance (series R-L): L di/dt = v - R i per phase, R + jX = (V_LL^2 / S)(pf + j sin),
* harmonic load: i_p = I1 cos(th_p - a) + sum_h I_h cos(h (th_p - a) + psi_h),
  th_p = w t - 2 pi p / 3,
* constant power: tau di/dt = i_ref - i + tau w J i (the lag acts in the synchronous frame;
  J is the 90-degree rotation (J x)_a = (x_c - x_b)/sqrt(3)), i_ref = (P v - Q J v) / sum(v^2)
  (instantaneous-power theory), constant current below v_min.

The inverter voltage is the applied dq command rotated with the frame (average model):
u_abc(t) = inverse Park of the command in force at t. Integrated with scipy's DOP853 at
tight tolerance, piece by piece between command switchings and load events. Nothing here
uses the simulator's network or load classes: only the scenario's numbers.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

S3 = math.sqrt(3.0)


def _jop(x):
    """90-degree rotation of a zero-sequence-free three-phase set."""
    return np.array([x[2] - x[1], x[0] - x[2], x[1] - x[0]]) / S3


def _u_abc(ud, uq, theta):
    out = np.empty(3)
    for p in range(3):
        th = theta - 2.0 * math.pi * p / 3.0
        out[p] = ud * math.cos(th) - uq * math.sin(th)
    return out


class AbcPlant:
    def __init__(self, R_f, L_f, C_f, f_0, V_base, loads):
        self.R, self.L, self.C = R_f, L_f, C_f
        self.w = 2.0 * math.pi * f_0
        self.V_ll = V_base
        self.v_peak = V_base * math.sqrt(2.0 / 3.0)
        self.rl = []  # (name, t_on, t_off, R, L)
        self.harm = []  # (name, t_on, t_off, I1, alpha, [(h, I_h, psi_h)])
        self.cpl = []  # (name, t_on, t_off, P, Q, tau, v_min)
        for ld in loads:
            typ = ld.type
            if typ == "constant_impedance":
                assert ld.topology == "series"
                Z = self.V_ll**2 / ld.S
                R = Z * ld.pf
                X = Z * math.sqrt(1.0 - ld.pf**2)
                assert X > 0
                self.rl.append((ld.name, ld.t_on, ld.t_off, R, X / self.w))
            elif typ == "harmonic":
                assert ld.fundamental == "current" and ld.distribution == "inverse"
                I1 = ld.S1 / (1.5 * self.v_peak)
                inv = np.array([1.0 / h for h in ld.orders])
                Ih = I1 * ld.thd / 100.0 * inv / np.linalg.norm(inv)
                if ld.phases == "rectifier":
                    psi = [math.pi if h % 6 == 5 else 0.0 for h in ld.orders]
                else:
                    psi = [math.radians(p) for p in ld.phases]
                self.harm.append(
                    (
                        ld.name,
                        ld.t_on,
                        ld.t_off,
                        I1,
                        math.acos(ld.pf),
                        list(zip(ld.orders, Ih, psi, strict=True)),
                    )
                )
            elif typ == "constant_power":
                self.cpl.append(
                    (ld.name, ld.t_on, ld.t_off, ld.P, ld.Q, ld.tau, ld.v_min_pu * self.v_peak)
                )
            else:
                raise ValueError(typ)
        self.n = 6 + 3 * len(self.rl) + 3 * len(self.cpl)

    @staticmethod
    def _on(t_on, t_off, t_mid):
        return t_mid >= t_on and (t_off is None or t_mid < t_off)

    def harmonic_current(self, t, t_mid):
        i = np.zeros(3)
        for _, t_on, t_off, I1, a, comps in self.harm:
            if not self._on(t_on, t_off, t_mid):
                continue
            for p in range(3):
                th = self.w * t - 2.0 * math.pi * p / 3.0
                i[p] += I1 * math.cos(th - a)
                for h, Ih, ps in comps:
                    i[p] += Ih * math.cos(h * (th - a) + ps)
        return i

    def rhs(self, t, y, ud, uq, t_mid):
        v, i_f = y[0:3], y[3:6]
        dy = np.zeros_like(y)
        i_o = self.harmonic_current(t, t_mid)
        o = 6
        for _, t_on, t_off, R, L in self.rl:
            i = y[o : o + 3]
            if self._on(t_on, t_off, t_mid):
                dy[o : o + 3] = (v - R * i) / L
                i_o = i_o + i
            o += 3
        for _, t_on, t_off, P, Q, tau, vmin in self.cpl:
            i = y[o : o + 3]
            if self._on(t_on, t_off, t_mid):
                s2 = float(v @ v)
                vmag = math.sqrt(2.0 * s2 / 3.0)
                jv = _jop(v)
                if vmag >= vmin:
                    iref = (P * v - Q * jv) / s2
                else:
                    iref = (2.0 / 3.0) * (P * v - Q * jv) / (vmin * vmag)
                dy[o : o + 3] = (iref - i) / tau + self.w * _jop(i)
                i_o = i_o + i
            o += 3
        u = _u_abc(ud, uq, self.w * t)
        dy[0:3] = (i_f - i_o) / self.C
        dy[3:6] = (u - self.R * i_f - v) / self.L
        return dy

    def load_current(self, t, y, t_mid):
        i_o = self.harmonic_current(t, t_mid)
        o = 6
        for _, t_on, t_off, *_ in self.rl:
            if self._on(t_on, t_off, t_mid):
                i_o = i_o + y[o : o + 3]
            o += 3
        for _, t_on, t_off, *_ in self.cpl:
            if self._on(t_on, t_off, t_mid):
                i_o = i_o + y[o : o + 3]
            o += 3
        return i_o

    def event_times(self):
        ts = []
        for rec in self.rl + self.harm + self.cpl:
            ts.append(rec[1])
            if rec[2] is not None:
                ts.append(rec[2])
        return ts

    def run(self, y0, pieces, t_eval, rtol=1e-10, atol=1e-7):
        """Integrate over pieces [(t0, t1, ud, uq)] (contiguous); sample at t_eval.

        Returns (v_abc (3, n), i_o_abc (3, n)) at t_eval (each t in [t0, t1) of its piece;
        right-continuous at events).
        """
        t_eval = np.asarray(t_eval, dtype=float)
        ev = sorted(set(self.event_times()))
        # split pieces at load events
        split = []
        for t0, t1, ud, uq in pieces:
            cuts = [t0] + [e for e in ev if t0 < e < t1] + [t1]
            for a, b in zip(cuts[:-1], cuts[1:], strict=False):
                split.append((a, b, ud, uq))
        v_out = np.full((3, t_eval.size), np.nan)
        io_out = np.full((3, t_eval.size), np.nan)
        y = np.array(y0, dtype=float)
        tol = 1e-12
        for a, b, ud, uq in split:
            mid = 0.5 * (a + b)
            mask = (t_eval >= a - tol) & (t_eval < b - tol)
            te = np.clip(t_eval[mask], a, b)
            sol = solve_ivp(
                self.rhs,
                (a, b),
                y,
                method="DOP853",
                rtol=rtol,
                atol=atol,
                args=(ud, uq, mid),
                dense_output=True,
            )
            if not sol.success:
                raise RuntimeError(sol.message)
            if te.size:
                Y = sol.sol(te)
                v_out[:, mask] = Y[0:3]
                io_out[:, mask] = np.stack(
                    [self.load_current(t, Y[:, i], mid) for i, t in enumerate(te)], axis=1
                )
            y = sol.y[:, -1]
        return v_out, io_out

    def run_closed_loop(
        self, y0, controller, n_steps, T_s, delay, u_init, t_eval, rtol=1e-10, atol=1e-7
    ):
        """Closed loop: at each t_k the dq sample (Park of the abc state, theta = w t_k) is
        given to ``controller(k, x_dq, i_o_dq) -> u_k``; u_k acts from t_k + delay.

        Returns (v_abc, i_o_abc) at t_eval and the applied commands (n_steps, 2).
        """
        t_eval = np.asarray(t_eval, dtype=float)
        ev = sorted(set(self.event_times()))
        v_out = np.full((3, t_eval.size), np.nan)
        io_out = np.full((3, t_eval.size), np.nan)
        y = np.array(y0, dtype=float)
        u_prev = np.asarray(u_init, dtype=float)
        cmds = np.zeros((n_steps, 2))
        tol = 1e-12
        for k in range(n_steps):
            tk = k * T_s
            # the sample at t_k (right-continuous at events)
            i_o = self.load_current(tk, y, tk + 1e-15)
            th = self.w * tk
            xd = [_park1(y[0:3], th), _park1(y[3:6], th)]
            x = np.array([xd[0][0], xd[0][1], xd[1][0], xd[1][1]])
            u = np.asarray(controller(k, x, np.array(_park1(i_o, th))), dtype=float)
            cmds[k] = u
            for a0, b0, uu in ((tk, tk + delay, u_prev), (tk + delay, tk + T_s, u)):
                cuts = [a0] + [e for e in ev if a0 < e < b0] + [b0]
                for a, b in zip(cuts[:-1], cuts[1:], strict=False):
                    mid = 0.5 * (a + b)
                    mask = (t_eval >= a - tol) & (t_eval < b - tol)
                    sol = solve_ivp(
                        self.rhs,
                        (a, b),
                        y,
                        method="DOP853",
                        rtol=rtol,
                        atol=atol,
                        args=(uu[0], uu[1], mid),
                        dense_output=True,
                    )
                    if not sol.success:
                        raise RuntimeError(sol.message)
                    if mask.any():
                        te = np.clip(t_eval[mask], a, b)
                        Y = sol.sol(te)
                        v_out[:, mask] = Y[0:3]
                        io_out[:, mask] = np.stack(
                            [self.load_current(t, Y[:, i], mid) for i, t in enumerate(te)], axis=1
                        )
                    y = sol.y[:, -1]
            u_prev = u
        return v_out, io_out, cmds


def _park1(x, th):
    """Park of one abc sample (own implementation, d-axis on phase a)."""
    c = [math.cos(th - 2.0 * math.pi * p / 3.0) for p in range(3)]
    s = [math.sin(th - 2.0 * math.pi * p / 3.0) for p in range(3)]
    d = 2.0 / 3.0 * (x[0] * c[0] + x[1] * c[1] + x[2] * c[2])
    q = -2.0 / 3.0 * (x[0] * s[0] + x[1] * s[1] + x[2] * s[2])
    return d, q
