"""Conventional cascaded dq PI voltage/current control (the paper's "Conventional PI").

Outer loop (capacitor voltage, from C dv/dt = i_f - i_o - j omega C v in dq):
    i_f* = i_ff + j omega C v + PI_v(r - v)          (i_ff: i_o through a low-pass)
Inner loop (inductor current, from L di/dt = u - v - R i - j omega L i):
    u = k_v v + j omega L i_f + PI_i(i_f* - i_f) - R_ad (i_f - i_o)
written out per axis (j x = [-x_q, x_d]): decoupling terms, a partial capacitor-voltage
feed-forward k_v and active damping by the capacitor current i_c = i_f - i_o.

Delay compensation. With 202 us of computation delay plus the zero-order hold, the
loop delay is about 330 us: at the 1.59 kHz LC resonance that is more than 180 degrees,
so *any* proportional inductor-current feedback on the raw sample pumps the resonance
(checked: every gain pair of a grid from 100 Hz to 1.5 kHz was unstable). The
proportional, damping and feed-forward terms therefore act on the state predicted one
period ahead with the nominal model, x^(k+1) = A x(k) + B_prev u(k-1) + B u(k-1) + E i_o(k)
(the delay-augmented model of lrmpc_ros.model with u(k) ~ u(k-1)), the standard
digital-control remedy; the voltage integrator acts on the *measured* error, so model
errors leave no steady-state offset. The prediction's u(k) ~ u(k-1) is wrong by a sign at
the Nyquist rate, so the damping that works is a *negative* R_ad; and with the full voltage
feed-forward (k_v = 1) the loop with the design loads diverges (radius 1.12, pi_design.py).

Tuning: kp_i = L_f omega_ci, ki_i = kp_i omega_ci / ratio_i; kp_v = C_f omega_cv,
ki_v = kp_v omega_cv / ratio_v. The defaults are one setting for every scenario, the
result of control/pi_design.py's search over the uncertainty box (spectral radius without
load, with the design loads and behind the design networks at the nominal plant and the 8
vertices, least harmonic impedance at 6 f_0), then checked in closed loop
(docs/robustness.md, "The PI baseline").
Bumpless start: at the first sample the current integrator is set so that the command is
the nominal steady-state input of the measured state.
Anti-windup: integrators freeze while the command or the current reference saturates.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.status import OPTIMAL
from lrmpc_ros.control.base import ControllerInput, ControllerOutput, check_finite_vector
from lrmpc_ros.model.lc_filter import delay_augmented_model


@dataclass(frozen=True)
class PIConfig:
    f_current_hz: float = 876.8  # inner current-loop crossover
    f_voltage_hz: float = 412.4  # outer voltage-loop crossover
    integral_ratio_current: float = 24.67  # omega_c / omega_i of the current loop
    integral_ratio_voltage: float = 2.109
    active_damping_ohm: float = -0.5091  # R_ad of u -= R_ad i_c (capacitor current)
    load_feedforward_hz: float = 1469.0  # low-pass of the i_o feed-forward; 0: unfiltered
    voltage_feedforward_gain: float = 0.3479  # k_v of the capacitor-voltage feed-forward
    current_limit_a: float = 0.0  # |i_f*| limit; 0 -> 1.5 x rated peak current

    def __post_init__(self) -> None:
        for f in fields(self):
            v = float(getattr(self, f.name))
            if not math.isfinite(v):
                raise ValueError(f"pi.{f.name} must be finite, got {v!r}")
            if f.name in _POSITIVE and v <= 0:
                raise ValueError(f"pi.{f.name} must be > 0, got {v!r}")
            if f.name in _NON_NEGATIVE and v < 0:
                raise ValueError(f"pi.{f.name} must be >= 0, got {v!r}")
        if self.voltage_feedforward_gain > 1:
            k_v = self.voltage_feedforward_gain
            raise ValueError(f"pi.voltage_feedforward_gain must be in [0, 1], got {k_v!r}")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> PIConfig:
        values = dict(values or {})
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown pi parameter(s) {unknown}")
        return cls(**values)


_POSITIVE = {"f_current_hz", "f_voltage_hz", "integral_ratio_current", "integral_ratio_voltage"}
_NON_NEGATIVE = {"load_feedforward_hz", "voltage_feedforward_gain", "current_limit_a"}


class PIController:
    """Cascaded dq PI with decoupling and load-current feed-forward; a make_step per sample."""

    name = "pi"

    def __init__(self, params: DGParameters, config: PIConfig | None = None):
        self.params = params
        self.config = config or PIConfig()
        c = self.config
        w_ci = 2 * math.pi * c.f_current_hz
        w_cv = 2 * math.pi * c.f_voltage_hz
        self.kp_i = params.L_f * w_ci
        self.ki_i = self.kp_i * w_ci / c.integral_ratio_current
        self.kp_v = params.C_f * w_cv
        self.ki_v = self.kp_v * w_cv / c.integral_ratio_voltage
        self.i_limit = c.current_limit_a or 1.5 * params.i_peak
        f_ff = c.load_feedforward_hz
        self.ff_pole = math.exp(-2 * math.pi * f_ff * params.T_s) if f_ff > 0 else 0.0
        m = delay_augmented_model(
            params.R_f, params.L_f, params.C_f, params.omega_0, params.T_s, params.delay
        )
        # x^(k+1) = Ax x + Au u(k-1) + E i_o  (u(k) ~ u(k-1) over the short rest of the period)
        self._Ax = m.A[:4, :4].copy()
        self._Au = (m.A[:4, 4:] + m.B[:4]).copy()
        self._E = m.E[:4].copy()
        self.reset()

    def reset(self) -> None:
        self._int_v = np.zeros(2)
        self._int_i = np.zeros(2)
        self._i_ff = np.zeros(2)
        self._u_prev: np.ndarray | None = None

    def command(self, inp: ControllerInput) -> ControllerOutput:
        """The whole step (nothing is deferred to :meth:`finish_step`)."""
        return self.make_step(inp)

    def finish_step(self) -> None:
        """Nothing to finish: every diagnostic is in the output of :meth:`command`."""

    def make_step(self, inp: ControllerInput) -> ControllerOutput:
        t0 = time.perf_counter()
        p, c = self.params, self.config
        x = check_finite_vector("x", inp.x, 4)
        i_o = check_finite_vector("i_o", inp.i_o, 2)
        r = check_finite_vector("r", inp.r, 2)
        w = inp.frame_omega(p.omega_0)
        v_meas = x[:2]
        if self._u_prev is None:  # first sample: no previous command known, no prediction
            x_hat = x
            self._i_ff = i_o
        else:
            x_hat = self._Ax @ x + self._Au @ self._u_prev + self._E @ i_o
            self._i_ff = self.ff_pole * self._i_ff + (1.0 - self.ff_pole) * i_o
        v, i_f = x_hat[:2], x_hat[2:]
        jv = np.array([-v[1], v[0]])
        ji = np.array([-i_f[1], i_f[0]])

        e_v = r - v
        i_ref = self._i_ff + w * p.C_f * jv + self.kp_v * e_v + self._int_v
        i_norm = float(np.hypot(*i_ref))
        i_sat = i_norm > self.i_limit
        if i_sat:
            i_ref = i_ref * (self.i_limit / i_norm)

        e_i = i_ref - i_f
        i_c = i_f - i_o  # capacitor current: predicted i_f less the measured i_o
        u = (
            c.voltage_feedforward_gain * v
            + w * p.L_f * ji
            + self.kp_i * e_i
            + self._int_i
            - c.active_damping_ohm * i_c
        )
        if self._u_prev is None:
            # bumpless start: the current integrator takes the value that makes the first
            # command the nominal steady-state input of the measured state
            u_ss = v + p.R_f * i_f + w * p.L_f * ji
            self._int_i = self._int_i + u_ss - u
            u = u_ss
        u_norm = float(np.hypot(*u))
        u_sat = u_norm > p.u_max
        if u_sat:
            u = u * (p.u_max / u_norm)
        if not (u_sat or i_sat):  # conditional integration (anti-windup), measured error
            self._int_v = self._int_v + self.ki_v * p.T_s * (r - v_meas)
        if not u_sat:
            self._int_i = self._int_i + self.ki_i * p.T_s * e_i
        self._u_prev = u
        return ControllerOutput(
            u=u,
            status=OPTIMAL,
            step_time_us=(time.perf_counter() - t0) * 1e6,
            extra={"saturated": float(u_sat or i_sat)},
        )
