"""Droop power-sharing core of one DG (paper section "Droop Control for Power Sharing").

Per sampling step, from the DG's terminal voltage v and output current i_o (dq, its own
frame, amplitude-invariant Park):

    P = 1.5 (v_d i_od + v_q i_oq),   Q = 1.5 (v_q i_od - v_d i_oq)       instantaneous
    P_f, Q_f = LPF(P), LPF(Q)          first order, cut-off f_c = 10 Hz (paper)
    f   = f_n - m P_f                  eq. (droop)
    v*_d = V_n - n Q_f,   v*_q = 0

The low-pass filter H(s) = w_c / (s + w_c) is discretised exactly for an input held over
each sampling period (zero-order hold): with a = exp(-w_c T_s),

    y_k = a y_{k-1} + (1 - a) x_k

so the response to a step applied at k = 0 is y_k = 1 - exp(-w_c (k + 1) T_s): the analytic
continuous response at t = (k + 1) T_s, i.e. the sample x_k is treated as held over
[t_k, t_k+1) and y_k is the filter output at the end of that interval (the value the droop
uses during it). The state starts at ``p_init`` / ``q_init`` (default 0: the DG starts at
no load).

Virtual impedance (a departure from eq. (droop), off by default): with a virtual
resistance R_v and reactance X_v (per unit of V_base^2 / S_base) the reference becomes
v* = [V_n - n Q_f, 0] - (R_v + j X_v) i_o, i_o optionally low-pass filtered
(``virtual_impedance_cutoff_hz``, 0 = the sample itself). X_v is ``virtual_reactance_pu``;
R_v follows the frequency droop, R_v = ``virtual_resistance_pu_per_m`` * m: at the
intended sharing (P_i ~ 1/m_i) the virtual drops R_v,i i_o,i of all DGs are then equal and
R_v drives no circulating current. With Table I's lines (0.018 pu on the 13.8 kV side) the
droop of eq. (droop) is small-signal unstable even with ideal voltage sources
(docs/multi_dg.md); config/droop.yaml sets the rule once for every DG, 0.25 pu per Hz/MW
(R_v = 0.15 pu at DG 1's m = 0.6 Hz/MW), which damps it.

Units of the gains (paper README item 8). Table I gives m = 0.6, 0.9 Hz/MW and
n = 0.5, 0.87 V/MVAr. Taken literally in volts at 600 V the voltage droop is negligible
(0.5 V/MVAr * 0.15 MVAr = 0.075 V on a 490 V reference). ``n_unit`` selects the reading:

* ``kV/MVAr_hv`` (default): kV line-to-line rms on the 13.8 kV side of the 600/13 800 V
  transformer per MVAr, the side on which Table I's line impedances are read too. Referred
  to the controller's dq reference (peak phase volts at 600 V) it is
  n * 1e3 * sqrt(2/3) * (600/13800) V per MVAr = 17.75 V/MVAr for n = 0.5 (3.6 % of the
  rated voltage per MVAr; 10.9 % at the DG's full 3 MVA).
* ``V/MVAr``: literal, dq volts (the d-axis reference) per MVAr.
* ``V/var``: dq volts per var (the internal unit).
* ``pu``: (dV / V_n) per (Q / S_base).

``m_unit``: ``Hz/MW`` (default, literal: 0.6 Hz/MW gives 0.18 Hz at 0.3 MW, 1.8 Hz = 3 % at
the 3 MW rating, a usual droop), ``Hz/W``, ``rad/s/W`` or ``pu`` ((df / f_n) per (P / S_base)).

Plain Python (numpy only), never rclpy; the droop node wraps one :class:`DroopController`
per DG.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

M_UNITS = ("Hz/MW", "Hz/W", "rad/s/W", "pu")
N_UNITS = ("kV/MVAr_hv", "V/MVAr", "V/var", "pu")

_V_PEAK_600 = 600.0 * math.sqrt(2.0 / 3.0)


def instantaneous_power(v_dq, i_dq) -> tuple[float, float]:
    """Three-phase instantaneous (P, Q) [W, var] from dq voltage and current (peak values).

    P = 1.5 (v_d i_d + v_q i_q), Q = 1.5 (v_q i_d - v_d i_q); frame invariant.
    """
    vd, vq = float(v_dq[0]), float(v_dq[1])
    idd, iq = float(i_dq[0]), float(i_dq[1])
    return 1.5 * (vd * idd + vq * iq), 1.5 * (vq * idd - vd * iq)


class FirstOrderLowPass:
    """y_k = a y_{k-1} + (1 - a) x_k, a = exp(-2 pi f_c T_s): exact ZOH discretisation of
    w_c / (s + w_c) (see the module docstring for the alignment)."""

    def __init__(self, cutoff_hz: float, T_s: float, y0: float = 0.0):
        cutoff_hz = _positive("cutoff_hz", cutoff_hz)
        T_s = _positive("T_s", T_s)
        self.cutoff_hz = cutoff_hz
        self.T_s = T_s
        self.a = math.exp(-2.0 * math.pi * cutoff_hz * T_s)
        self.y0 = _finite("y0", y0)
        self.y = self.y0

    def reset(self, y0: float | None = None) -> None:
        self.y = self.y0 if y0 is None else _finite("y0", y0)

    def step(self, x: float) -> float:
        self.y = self.a * self.y + (1.0 - self.a) * x
        return self.y

    def frequency_response(self, f_hz: float) -> complex:
        """H(e^{j w T_s}) of the discrete filter at f_hz."""
        z = complex(
            math.cos(2 * math.pi * f_hz * self.T_s), math.sin(2 * math.pi * f_hz * self.T_s)
        )
        return (1.0 - self.a) * z / (z - self.a)


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _positive(name: str, value: Any) -> float:
    v = _finite(name, value)
    if v <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class DroopConfig:
    """Droop settings of one DG (the ``droop`` node's parameters, config/droop.yaml).

    m, n: gains in ``m_unit`` / ``n_unit`` (>= 0; 0 disables that axis).
    f_n [Hz], V_n [V, dq peak phase; 0 -> V_base sqrt(2/3)]: no-load frequency and voltage.
    cutoff_hz: LPF cut-off (10 Hz, paper). T_s: sampling period [s].
    S_base [VA], V_base [V LL rms], transformer_ratio (LV/HV): for the unit conversions.
    p_init, q_init: initial filter state [W, var].
    virtual_resistance_pu_per_m: R_v per unit of m (pu per m_unit); virtual_reactance_pu:
    X_v [pu]; virtual_impedance_cutoff_hz: LPF on i_o for both (0: none).
    """

    m: float
    n: float
    m_unit: str = "Hz/MW"
    n_unit: str = "kV/MVAr_hv"
    f_n: float = 60.0
    V_n: float = 0.0
    cutoff_hz: float = 10.0
    T_s: float = 250e-6
    S_base: float = 3.0e6
    V_base: float = 600.0
    transformer_ratio: float = 600.0 / 13800.0
    p_init: float = 0.0
    q_init: float = 0.0
    virtual_resistance_pu_per_m: float = 0.0
    virtual_reactance_pu: float = 0.0
    virtual_impedance_cutoff_hz: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("m_unit", "n_unit"):
                continue
            v = _finite(f.name, getattr(self, f.name))
            object.__setattr__(self, f.name, v)
        for name in (
            "m",
            "n",
            "V_n",
            "virtual_resistance_pu_per_m",
            "virtual_reactance_pu",
            "virtual_impedance_cutoff_hz",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("f_n", "cutoff_hz", "T_s", "S_base", "V_base", "transformer_ratio"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.m_unit not in M_UNITS:
            raise ValueError(f"m_unit must be one of {list(M_UNITS)}, got {self.m_unit!r}")
        if self.n_unit not in N_UNITS:
            raise ValueError(f"n_unit must be one of {list(N_UNITS)}, got {self.n_unit!r}")
        for name in ("cutoff_hz", "virtual_impedance_cutoff_hz"):
            if getattr(self, name) * self.T_s >= 0.5:
                raise ValueError(
                    f"{name} must be below the Nyquist frequency 1/(2 T_s) = "
                    f"{0.5 / self.T_s:g} Hz, got {getattr(self, name)!r}"
                )
        if self.V_n == 0.0:
            object.__setattr__(self, "V_n", self.V_base * math.sqrt(2.0 / 3.0))

    # --- the gains in SI ----------------------------------------------------------------
    @property
    def m_hz_per_w(self) -> float:
        """Frequency droop in Hz per W."""
        u = self.m_unit
        if u == "Hz/MW":
            return self.m * 1e-6
        if u == "Hz/W":
            return self.m
        if u == "rad/s/W":
            return self.m / (2.0 * math.pi)
        return self.m * self.f_n / self.S_base  # pu

    @property
    def n_v_per_var(self) -> float:
        """Voltage droop in dq volts (peak phase, 600 V side) per var."""
        u = self.n_unit
        if u == "V/MVAr":
            return self.n * 1e-6
        if u == "V/var":
            return self.n
        if u == "kV/MVAr_hv":
            return self.n * 1e3 * math.sqrt(2.0 / 3.0) * self.transformer_ratio * 1e-6
        return self.n * self.V_n / self.S_base  # pu

    @property
    def virtual_resistance_pu(self) -> float:
        """R_v [pu] = virtual_resistance_pu_per_m * m (the same rule for every DG)."""
        return self.virtual_resistance_pu_per_m * self.m

    @property
    def z_base(self) -> float:
        """Base impedance V_base^2 / S_base [ohm] of the virtual-impedance per-unit values."""
        return self.V_base**2 / self.S_base

    def droop_line(self, P: float, Q: float) -> tuple[float, float]:
        """(f [Hz], v*_d [V]) on the droop characteristic for averaged P [W], Q [var]."""
        return self.f_n - self.m_hz_per_w * P, self.V_n - self.n_v_per_var * Q

    def as_dict(self) -> dict[str, Any]:
        """The settings as they act on this DG (a run's record): the virtual resistance as
        its value R_v (``virtual_resistance_pu``, ``virtual_resistance_ohm``) in place of the
        rule it comes from; the gains also in SI."""
        d: dict[str, Any] = {}
        for f in fields(self):
            if f.name == "virtual_resistance_pu_per_m":
                d["virtual_resistance_pu"] = self.virtual_resistance_pu
            else:
                d[f.name] = getattr(self, f.name)
        d["m_hz_per_w"] = self.m_hz_per_w
        d["n_v_per_var"] = self.n_v_per_var
        d["virtual_resistance_ohm"] = self.virtual_resistance_pu * self.z_base
        d["virtual_reactance_ohm"] = self.virtual_reactance_pu * self.z_base
        return d

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> DroopConfig:
        """From flat parameters (a params file); unknown keys raise ValueError naming them."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown droop parameter(s) {unknown}; known: {sorted(known)}")
        for req in ("m", "n"):
            if req not in values:
                raise ValueError(f"{req}: required droop parameter missing")
        return cls(**values)


DROOP_KEYS = frozenset(f.name for f in fields(DroopConfig))


@dataclass(frozen=True)
class DroopOutput:
    """One step of the droop: the references for the voltage controller and the frame speed."""

    k: int
    f_hz: float  # DG frequency f_i [Hz]
    v_ref: np.ndarray  # [v*_d, v*_q] [V], read-only
    p: float  # instantaneous P [W] of this sample
    q: float  # instantaneous Q [var]
    p_filtered: float  # P_DG (low-pass filtered) [W]
    q_filtered: float  # Q_DG [var]

    @property
    def omega(self) -> float:
        """Frame speed 2 pi f_i [rad/s]."""
        return 2.0 * math.pi * self.f_hz


class DroopController:
    """One DG's droop: instantaneous P, Q -> LPF -> (f_i, v*_d, v*_q = 0); do-mpc-like
    ``make_step`` per sample."""

    def __init__(self, config: DroopConfig):
        if not isinstance(config, DroopConfig):
            raise ValueError(f"config must be a DroopConfig, got {type(config).__name__}")
        self.config = config
        self._m = config.m_hz_per_w
        self._n = config.n_v_per_var
        self.lpf_p = FirstOrderLowPass(config.cutoff_hz, config.T_s, config.p_init)
        self.lpf_q = FirstOrderLowPass(config.cutoff_hz, config.T_s, config.q_init)
        zb = config.z_base
        self._rv = config.virtual_resistance_pu * zb
        self._xv = config.virtual_reactance_pu * zb
        fz = config.virtual_impedance_cutoff_hz
        self._a_io = math.exp(-2.0 * math.pi * fz * config.T_s) if fz > 0 else 0.0
        self.reset()

    def reset(self) -> None:
        self.lpf_p.reset()
        self.lpf_q.reset()
        self._io = None
        self.k = 0

    def make_step(self, v_dq, i_o_dq) -> DroopOutput:
        """Droop outputs from the sample (v_dq, i_o_dq) [V, A] of this step."""
        v = _vector2("v_dq", v_dq)
        i = _vector2("i_o_dq", i_o_dq)
        p = 1.5 * (v[0] * i[0] + v[1] * i[1])
        q = 1.5 * (v[1] * i[0] - v[0] * i[1])
        pf = self.lpf_p.step(p)
        qf = self.lpf_q.step(q)
        c = self.config
        ref = np.array([c.V_n - self._n * qf, 0.0])
        if self._rv or self._xv:
            a = self._a_io
            self._io = i if self._io is None or a == 0.0 else a * self._io + (1.0 - a) * i
            io = self._io
            ref[0] -= self._rv * io[0] - self._xv * io[1]
            ref[1] -= self._rv * io[1] + self._xv * io[0]
        ref.flags.writeable = False
        out = DroopOutput(self.k, c.f_n - self._m * pf, ref, p, q, pf, qf)
        self.k += 1
        return out


def _vector2(name: str, value: Any) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 2 finite numbers, got {value!r}") from None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 2 finite numbers, got {value!r}")
    return a
