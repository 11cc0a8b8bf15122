"""What a genuine signal of one DG can be: magnitudes from its ratings, and the step window.

Every number that reaches a node over the network is checked against these bounds before
any core sees it (:mod:`lrmpc_ros.common.inbound`). They are derived here, in one place,
from the DG's parameters (:class:`~lrmpc_ros.common.dg.DGParameters`), never written per
node:

* voltages (measured v_d, v_q, droop references) within ``SIGNAL_MARGIN`` times v_peak,
  currents (i_fd, i_fq, i_od, i_oq, the GP's load-current prediction) within
  ``SIGNAL_MARGIN`` times i_peak. No genuine sample comes near: the largest measured in
  the shipped scenarios is the unstable PI baseline on the droop network, 3.8 v_peak and
  2.5 i_peak; a NaN, an Inf or an outsider's 1e6 V is far outside;
* the inverter command u_d, u_q within ``SIGNAL_MARGIN`` times u_max: a controller's command
  lies inside the input set (|u| <= u_max = V_dc / sqrt(3)) and the plant saturates it
  there anyway, so this only keeps garbage out;
* a frame frequency within ``FREQUENCY_BAND`` times f_0 (droop moves it by tenths of a Hz;
  the unstable PI baseline swings it over 54-64 Hz at 60 Hz);
* a voltage reference set from outside (``/<dg>/reference`` without a step, the
  ``reference.*`` parameters) inside the state constraint set X, |v*| <= v_max_pu v_peak;
* a time stamp t of step k with |t - k T_s| <= T_s / 2 (the plant stamps t_k = k T_s), so
  a finite, bounded step also bounds the time; a frame angle within one turn either way;
* a step at most ``step_window`` ahead of the one a node expects (:class:`StepWindow`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lrmpc_ros.common.dg import DGParameters

#: "a few times the rating": the bound on voltages, currents and commands, per unit
SIGNAL_MARGIN = 10.0
#: frame frequencies a DG may run at, per unit of f_0
FREQUENCY_BAND = (0.5, 1.5)
#: the state constraint X of the controllers (tube_controller.TubeControllerConfig default)
V_MAX_PU = 1.5
#: simulated time a genuine input can be ahead of the expected one: a reader's queue holds
#: 100 samples (ros_common.qos.LOCKSTEP_DEPTH), 25 ms at T_s = 250 us
STEP_WINDOW_S = 0.025


@dataclass(frozen=True)
class SignalBounds:
    """The bounds of one DG's signals (SI units); see the module docstring."""

    T_s: float  # [s]
    v_abs: float  # |v_d|, |v_q| measured [V]
    i_abs: float  # every current [A]
    u_abs: float  # |u_d|, |u_q| commanded [V]
    f_range: tuple[float, float]  # frame frequency [Hz]
    v_ref_abs: float  # |v*_d|, |v*_q| of a reference set from outside [V]
    step_window: int  # steps a genuine input may be ahead of the expected one

    @classmethod
    def of(cls, p: DGParameters, v_max_pu: float = V_MAX_PU) -> SignalBounds:
        """The bounds of the DG ``p`` whose controller keeps |v| <= ``v_max_pu`` v_peak."""
        if not (math.isfinite(v_max_pu) and v_max_pu > 0):
            raise ValueError(f"v_max_pu must be finite and > 0, got {v_max_pu!r}")
        return cls(
            T_s=p.T_s,
            v_abs=SIGNAL_MARGIN * p.v_peak,
            i_abs=SIGNAL_MARGIN * p.i_peak,
            u_abs=SIGNAL_MARGIN * p.u_max,
            f_range=(FREQUENCY_BAND[0] * p.f_0, FREQUENCY_BAND[1] * p.f_0),
            v_ref_abs=v_max_pu * p.v_peak,
            step_window=max(1, round(STEP_WINDOW_S / p.T_s)),
        )

    @property
    def p_abs(self) -> float:
        """|P|, |Q| [W, var]: 1.5 (v_d i_d + v_q i_q) at the voltage and current bounds."""
        return 3.0 * self.v_abs * self.i_abs

    @property
    def omega_range(self) -> tuple[float, float]:
        """Frame speed [rad/s] of ``f_range``."""
        return (2.0 * math.pi * self.f_range[0], 2.0 * math.pi * self.f_range[1])


STALE, EXPECTED, AHEAD, FUTURE = "stale", "expected", "ahead", "future"


class StepWindow:
    """Which step numbers of one input stream a node accepts (ROS-free).

    :meth:`classify` of a step k against the step the node expects: ``stale`` (k below
    it), ``expected`` (equal), ``ahead`` (at most ``window`` steps ahead: samples were
    lost, e.g. a slow reader in free-running mode) or ``future`` (further: rejected, one
    message cannot move a node ahead). A genuine stream that really has moved further on
    (a reader that fell more than ``window`` behind) is followed again once a second
    message continues the rejected one: k within ``window`` after the last future step.
    """

    def __init__(self, window: int):
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an integer >= 1, got {window!r}")
        self.window = window
        self._last_future: int | None = None

    def classify(self, k: int, expected: int) -> str:
        if k < expected:
            return STALE
        if k == expected:
            self._last_future = None
            return EXPECTED
        if k - expected <= self.window:
            self._last_future = None
            return AHEAD
        follows = self._last_future is not None and 0 < k - self._last_future <= self.window
        self._last_future = k
        if follows:  # the stream itself is there: follow it
            self._last_future = None
            return AHEAD
        return FUTURE
