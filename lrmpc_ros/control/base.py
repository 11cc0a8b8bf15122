"""The one interface every controller implements (do-mpc style: one ``make_step`` per sample).

A controller sees, at control step k, the (noisy) measured state x_t = [v_d, v_q, i_fd, i_fq],
the measured load current i_o, the voltage reference r = [v_d*, v_q*], and optionally the
GP estimate computed during step k-1 (so the estimator is never on the critical path).
It returns the inverter-voltage command u_t = [u_d, u_q], which the plant applies after
the computation delay, plus what it did (status, step time, tube margins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lrmpc_ros.common.status import FALLBACK_STATUSES, OPTIMAL


@dataclass(frozen=True)
class ControllerInput:
    """Everything a controller may use at step k (SI units, dq frame)."""

    k: int
    t: float
    x: np.ndarray  # measured [v_d, v_q, i_fd, i_fq]  [V, V, A, A]
    i_o: np.ndarray  # measured load current [i_od, i_oq] [A]
    r: np.ndarray  # voltage reference [v_d*, v_q*] [V]
    estimate: Any = None  # GPPrediction from samples <= k-1 (offsets 1.. -> steps k..), or None
    omega: float | None = None  # frame speed [rad/s] if it differs from omega_0 (droop)

    def frame_omega(self, omega_0: float) -> float:
        """The DG frame's speed [rad/s] at this step: ``omega``, else the nominal omega_0."""
        return omega_0 if self.omega is None else float(self.omega)


@dataclass(frozen=True)
class ControllerOutput:
    u: np.ndarray  # command [u_d, u_q] [V], finite, inside the input set
    status: str = OPTIMAL
    step_time_us: float = 0.0  # wall time of the whole controller step [us]
    # of which the call into the QP solver, its data update included [us] (nan: no QP)
    qp_time_us: float = math.nan
    qp_iterations: int = 0
    margins: dict[str, float] = field(default_factory=dict)  # tightening per constraint
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def fallback(self) -> bool:
        return self.status in FALLBACK_STATUSES


class Controller(Protocol):
    """``make_step`` = ``command`` + ``finish_step``. A loop that sends the command
    before the bookkeeping calls the two halves: ``command`` returns u(k) (its
    ``step_time_us`` times the deadline's path), ``finish_step`` then completes the
    output's ``margins`` and ``extra`` in place and does what only later steps use."""

    name: str

    def make_step(self, inp: ControllerInput) -> ControllerOutput: ...

    def command(self, inp: ControllerInput) -> ControllerOutput: ...

    def finish_step(self) -> None: ...

    def reset(self) -> None: ...


def check_finite_vector(name: str, value: Any, size: int) -> np.ndarray:
    """Return ``value`` as a float vector of ``size`` or raise ValueError naming it."""
    a = np.asarray(value, dtype=float)
    if a.shape != (size,):
        a = a.reshape(-1)
        if a.shape != (size,):
            raise ValueError(f"{name} must have {size} elements, got shape {np.shape(value)}")
    # element by element in Python: for a handful of entries this is cheaper than numpy's
    # reductions, and it has no floating-point error state (no warning on inf - inf)
    if not all(map(math.isfinite, a.tolist())):
        raise ValueError(f"{name} must be finite, got {a}")
    return a
