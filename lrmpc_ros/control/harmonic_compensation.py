"""Resonant compensation of the load's dq ripple: a learned periodic input correction.

Beyond the paper (README "Departures", docs/harmonics.md). A three-phase load with the
harmonics 6n +- 1 (5th/11th negative sequence, 7th/13th positive) makes the dq voltage
error ripple at h f, h = +-6, +-12 (f: the DG frame's frequency; the sign is the
sequence). The tube MPC rejects that ripple only as well as its preview and its robust
ancillary gain K allow: with K the closed loop's output impedance at 660 / 780 Hz is
about twice the passive filter's (docs/robustness.md), so the 11th and 13th harmonics
were amplified. This module learns, per component h, the complex amplitude c_h of the
input that cancels the voltage error at that frequency,

    e(k) = (r_d - v_d(k)) + j (r_q - v_q(k))                    (complex dq error)
    c_h <- c_h + (gamma / g_h) e(k) exp(-j h theta_k)           (demodulate, integrate)
    u_h(k) = sum_h c_h exp(j h theta_k),  theta_{k+1} = theta_k + omega T_s,

and the controller applies u = u_MPC + u_h. g_h = G(exp(j |h| omega T_s)) is the
closed-loop gain from an input of sequence sign(h) to the same sequence of v, with G the
delay-augmented nominal model closed by K (:func:`sequence_gain`): dividing by it makes
each update a contraction of that component's error by 1 - gamma in the averaged
(slowly varying) sense. Its phase varies by at most 4 degrees over the whole uncertainty
box (test_harmonic_compensation), so the correction converges at every vertex; gamma is
kept small (time constant 1 / gamma steps) because the loop it closes also holds the
network and the loads (a constant-power load, other DGs in parallel), which the nominal
G does not: docs/harmonics.md has the measured stability limit.

|u_h| <= sum_h |c_h| <= cap (anti-windup: the amplitudes are scaled back together), and
the QP plans with the input set shrunk by cap, so u_MPC + u_h stays inside U.
"""

from __future__ import annotations

import cmath
import math

import numpy as np

__all__ = ["HarmonicCompensator", "compensated_orders", "sequence_gain"]


def compensated_orders(ripple_order: int, multiples: int) -> tuple[int, ...]:
    """The dq frequencies (multiples of f, signed by sequence): +-ripple_order n, n <= multiples."""
    if int(ripple_order) != ripple_order or ripple_order < 1:
        raise ValueError(f"ripple_order must be an integer >= 1, got {ripple_order!r}")
    if int(multiples) != multiples or multiples < 1:
        raise ValueError(f"multiples must be an integer >= 1, got {multiples!r}")
    pos = [int(ripple_order) * n for n in range(1, int(multiples) + 1)]
    return tuple(sorted([-h for h in pos] + pos))


def sequence_gain(A, B, K, order: int, omega: float, T_s: float) -> complex:
    """g_h: the steady-state gain of the closed loop z+ = (A + B K) z + B u from an input
    u_d + j u_q = exp(j h omega t) to v_d + j v_q (the first two states), at that same
    frequency and sequence. A (n, n), B (n, 2), K (2, n); order h != 0."""
    A, B, K = (np.asarray(a, dtype=float) for a in (A, B, K))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape != (n, 2) or K.shape != (2, n):
        raise ValueError(
            f"A, B, K must be (n, n), (n, 2), (2, n); got {A.shape}, {B.shape}, {K.shape}"
        )
    if order == 0 or int(order) != order:
        raise ValueError(f"order must be a non-zero integer, got {order!r}")
    if not (math.isfinite(omega) and omega > 0 and math.isfinite(T_s) and T_s > 0):
        raise ValueError(f"omega and T_s must be finite and > 0, got {omega!r}, {T_s!r}")
    sign = 1 if order > 0 else -1
    zeta = cmath.exp(1j * abs(order) * omega * T_s)
    # a real input [cos; sign sin] = Re([1; -j sign] exp(j |w| t)); its response
    # Re(Y exp(j |w| t)) has the component (Y_d + j Y_q) / 2 at +|w| and
    # (conj Y_d + j conj Y_q) / 2 at -|w|: the same sequence is the one of sign(h)
    Y = np.linalg.solve(zeta * np.eye(n) - A - B @ K, B)[:2] @ np.array([1.0, -1j * sign])
    if sign > 0:
        return complex((Y[0] + 1j * Y[1]) / 2)
    return complex((np.conj(Y[0]) + 1j * np.conj(Y[1])) / 2)


class HarmonicCompensator:
    """The learned periodic input u_h of the module docstring, one ``make_step`` per step.

    gains: {h: g_h} (:func:`sequence_gain`); gain: gamma in (0, 1); cap: bound on
    |u_h| [V]; T_s: the sampling period [s].
    """

    def __init__(self, gains: dict[int, complex], gain: float, cap: float, T_s: float):
        if not gains:
            raise ValueError("gains must name at least one order")
        for h, g in gains.items():
            if not (cmath.isfinite(g) and abs(g) > 1e-9):
                raise ValueError(f"gains[{h}] must be finite and non-zero, got {g!r}")
        if not (math.isfinite(gain) and 0 < gain < 1):
            raise ValueError(f"gain must be in (0, 1), got {gain!r}")
        if not (math.isfinite(cap) and cap > 0):
            raise ValueError(f"cap must be finite and > 0, got {cap!r}")
        self.orders = tuple(sorted(gains))
        self.gain = float(gain)
        self.cap = float(cap)
        self.T_s = float(T_s)
        self._step_gain = [self.gain / complex(gains[h]) for h in self.orders]
        self.reset()

    def reset(self) -> None:
        self._c = [0j] * len(self.orders)
        self._theta = 0.0

    @property
    def amplitudes(self) -> dict[int, complex]:
        """{h: c_h}, the learned complex amplitudes [V]."""
        return dict(zip(self.orders, self._c, strict=True))

    def make_step(self, v_error: np.ndarray, omega: float) -> np.ndarray:
        """u_h(k) (2,) [V] from e(k) = r - v(k) (2,) [V] and the frame frequency [rad/s].

        Updates every c_h with e(k), then returns sum_h c_h exp(j h theta_k) and advances
        theta by omega T_s."""
        e = complex(float(v_error[0]), float(v_error[1]))
        if not cmath.isfinite(e):
            raise ValueError(f"v_error must be finite, got {v_error!r}")
        if not (math.isfinite(omega) and omega > 0):
            raise ValueError(f"omega must be finite and > 0, got {omega!r}")
        theta = self._theta
        rot = [cmath.exp(1j * h * theta) for h in self.orders]
        c = [ci + k * e / r for ci, k, r in zip(self._c, self._step_gain, rot, strict=True)]
        total = sum(abs(ci) for ci in c)
        if total > self.cap:  # anti-windup: |u_h| <= sum |c_h| <= cap
            c = [ci * (self.cap / total) for ci in c]
        self._c = c
        u = sum(ci * r for ci, r in zip(c, rot, strict=True))
        # theta wraps at 2 pi: exp(j h theta) needs it only modulo 2 pi for integer h
        self._theta = (theta + omega * self.T_s) % (2 * math.pi)
        return np.array([u.real, u.imag])
