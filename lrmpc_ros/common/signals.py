"""The signals one DG exchanges per control step, and their channel layouts on the wire.

Per step k the plant samples a DG (:class:`Measurement`), the controller answers with a
command, and under droop the droop stage produces a reference (:class:`DroopReference`).
Each travels as a named numeric vector; the ``*_CHANNELS`` lists are the names, in
order, and the one definition of each layout (docs/ros.md tabulates units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MEASUREMENT_CHANNELS = ["step", "t", "v_d", "v_q", "i_fd", "i_fq", "i_od", "i_oq", "theta"]
COMMAND_CHANNELS = ["step", "u_d", "u_q"]
#: a DG under droop control: the command also carries the frame frequency f [Hz] of step k
COMMAND_CHANNELS_F = ["step", "u_d", "u_q", "f"]
REFERENCE_CHANNELS = ["v_d", "v_q"]  # optional third: "omega" [rad/s]
#: the droop node's reference of step k (lockstep): r, omega [rad/s], f [Hz] and its P, Q
DROOP_REFERENCE_CHANNELS = ["step", "v_d", "v_q", "omega", "f", "p", "q", "p_filt", "q_filt"]


@dataclass(frozen=True)
class Measurement:
    """Noisy sample of one DG at step k (SI units, the DG's dq frame). Arrays are read-only."""

    k: int
    t: float
    v_dq: np.ndarray
    i_f_dq: np.ndarray
    i_o_dq: np.ndarray
    theta: float

    @property
    def x(self) -> np.ndarray:
        """[v_d, v_q, i_fd, i_fq]: the controllers' state vector."""
        return np.concatenate([self.v_dq, self.i_f_dq])

    @property
    def p(self) -> float:
        """Instantaneous three-phase active power into the DG's output [W] (from v, i_o)."""
        return 1.5 * float(self.v_dq[0] * self.i_o_dq[0] + self.v_dq[1] * self.i_o_dq[1])

    @property
    def q(self) -> float:
        """Instantaneous reactive power [var]: 1.5 (v_q i_od - v_d i_oq)."""
        return 1.5 * float(self.v_dq[1] * self.i_o_dq[0] - self.v_dq[0] * self.i_o_dq[1])

    def values(self) -> np.ndarray:
        """Channel values in MEASUREMENT_CHANNELS order."""
        return np.concatenate(
            ([float(self.k), self.t], self.v_dq, self.i_f_dq, self.i_o_dq, [self.theta])
        )

    @classmethod
    def from_values(cls, v: np.ndarray) -> Measurement:
        """Inverse of :meth:`values` (``v`` is copied)."""
        v = np.array(v, dtype=float)
        if v.shape != (len(MEASUREMENT_CHANNELS),):
            raise ValueError(f"a measurement has {len(MEASUREMENT_CHANNELS)} values, got {v.shape}")
        return cls(int(v[0]), float(v[1]), v[2:4], v[4:6], v[6:8], float(v[8]))


@dataclass(frozen=True)
class DroopReference:
    """One step of the droop stage: the DG's voltage reference and frame frequency."""

    k: int
    r: np.ndarray  # [v*_d, v*_q] [V]
    omega: float  # [rad/s]
    f_hz: float  # [Hz]
    extras: dict  # p, q, p_filt, q_filt [W, var] for the recorded row

    @property
    def row(self) -> dict[str, float]:
        return {**self.extras, "f_hz": self.f_hz}


def droop_reference_values(k: int, d) -> list[float]:
    """Channel values (DROOP_REFERENCE_CHANNELS) of a droop core output ``d``."""
    return [
        float(k),
        float(d.v_ref[0]),
        float(d.v_ref[1]),
        float(d.omega),
        float(d.f_hz),
        float(d.p),
        float(d.q),
        float(d.p_filtered),
        float(d.q_filtered),
    ]
