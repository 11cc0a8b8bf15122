"""Parameters of one DG unit: inverter, LC filter and ratings (paper Table I).

Conventions used throughout the project
---------------------------------------
* dq quantities use the amplitude-invariant Park transform: a balanced phase voltage
  ``v_a = V cos(theta + phi)`` gives ``v_d = V cos(phi)``, ``v_q = V sin(phi)``; so the
  voltage reference is the *peak phase* voltage ``V_base * sqrt(2/3)`` (489.9 V at 600 V)
  and the three-phase power is ``P = 1.5 (v_d i_d + v_q i_q)``,
  ``Q = 1.5 (v_q i_d - v_d i_q)``.
* ``L_f`` defaults to 100 uH, not the 100 mH printed in Table I (paper README item 1:
  100 mH would drop 12.3 kV at the rated load, beyond what V_dc = 2000 V supplies).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any


def _check_positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class DGParameters:
    """One DG: LC filter, ratings and sampling (SI units; defaults = Table I, corrected).

    Attributes
    ----------
    R_f, L_f, C_f : filter resistance [ohm], inductance [H], capacitance [F].
    f_0 : nominal frequency [Hz]; omega_0 = 2 pi f_0 is the dq frame speed.
    S_base : DG rating [VA]. V_base : rated line-to-line rms voltage [V].
    V_dc : DC-link voltage [V]; the inverter's linear range is V_dc / sqrt(3) peak phase.
    T_s : sampling period of the controller [s].
    delay : computation (plus sampling) delay [s] between the sample at k and the
        instant the command computed from it takes effect (paper: 202 us).
    transformer_ratio : 600/13 800 V, used only to refer line impedances (multi-DG).
    """

    R_f: float = 1.5e-3
    L_f: float = 100e-6
    C_f: float = 100e-6
    f_0: float = 60.0
    S_base: float = 3.0e6
    V_base: float = 600.0
    V_dc: float = 2000.0
    T_s: float = 250e-6
    delay: float = 202e-6
    transformer_ratio: float = 600.0 / 13800.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _check_positive(f.name, getattr(self, f.name)))
        if self.delay >= self.T_s:
            raise ValueError(
                f"delay must be shorter than T_s (got delay={self.delay}, T_s={self.T_s}); "
                "a delay of one period or more is not modelled"
            )

    # --- derived quantities -------------------------------------------------------
    @property
    def omega_0(self) -> float:
        """Nominal angular frequency [rad/s]."""
        return 2.0 * math.pi * self.f_0

    @property
    def v_peak(self) -> float:
        """Rated peak phase voltage [V]: the d-axis voltage reference (489.9 V)."""
        return self.V_base * math.sqrt(2.0 / 3.0)

    @property
    def i_peak(self) -> float:
        """Rated peak phase current [A] (base current in dq, amplitude invariant)."""
        return self.S_base / (1.5 * self.v_peak)

    @property
    def z_base(self) -> float:
        """Base impedance V_base^2 / S_base [ohm]."""
        return self.V_base**2 / self.S_base

    @property
    def u_max(self) -> float:
        """Peak phase voltage the inverter can synthesise (space-vector limit) [V]."""
        return self.V_dc / math.sqrt(3.0)

    # --- construction -------------------------------------------------------------
    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> DGParameters:
        """Build from a mapping (e.g. a params file); unknown keys raise ValueError."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown DG parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**values)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class Uncertainty:
    """Relative deviation of the true filter from the nominal one (paper section V).

    The true plant uses R_f (1 + dR_rel), L_f (1 + dL_rel), C_f (1 + dC_rel); the
    paper's case is dR = 0.1 R_f, dC = 0.1 C_f, dL = 0.2 L_f. Signs are free, magnitudes
    must stay below 1 so the true parameters remain positive.
    """

    dR_rel: float = 0.1
    dL_rel: float = 0.2
    dC_rel: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            v = float(getattr(self, f.name))
            if not math.isfinite(v) or abs(v) >= 1.0:
                raise ValueError(f"{f.name} must be finite with |{f.name}| < 1, got {v!r}")
            object.__setattr__(self, f.name, v)

    def apply(self, nominal: DGParameters) -> DGParameters:
        """The true parameters: nominal filter values scaled by (1 + d*_rel)."""
        return replace(
            nominal,
            R_f=nominal.R_f * (1.0 + self.dR_rel),
            L_f=nominal.L_f * (1.0 + self.dL_rel),
            C_f=nominal.C_f * (1.0 + self.dC_rel),
        )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> Uncertainty:
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown uncertainty parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**values)
