"""Messages in: the per-step signals decoded from (frame, names, values) and checked (ROS-free).

Whatever arrives on a node's input topic is untrusted: a NaN, a wrong layout, a step or a
time stamp out of range, a message of another run. Each function here either returns the
decoded signal, equal value for value to what the sender encoded, or raises
:class:`Rejected` naming the counter it belongs to and the reason; no core ever sees a
rejected message and no callback sees another exception.

* :func:`check_frame`: the header's frame id names this run and this DG
  (``<run_id>/<dg>/dq``, :func:`expected_frame`), else ``foreign_messages``; a standalone
  node without a run id takes any frame (``ros2 topic pub`` leaves it empty);
* :func:`measurement`, :func:`command`, :func:`reference`, :func:`droop_reference`: the
  full channel layout of :mod:`lrmpc_ros.common.signals`, every value finite and within
  the DG's :class:`~lrmpc_ros.common.bounds.SignalBounds`, an integer step, a time stamp
  that matches the step; else ``bad_messages``.

Whether a (valid) step is the one a node expects is the node's business
(:class:`~lrmpc_ros.common.bounds.StepWindow`: ``stale_*``, ``future_steps``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.signals import (
    COMMAND_CHANNELS,
    COMMAND_CHANNELS_F,
    DROOP_REFERENCE_CHANNELS,
    MEASUREMENT_CHANNELS,
    REFERENCE_CHANNELS,
    DroopReference,
    Measurement,
)

BAD, FOREIGN, FUTURE = "bad_messages", "foreign_messages", "future_steps"
#: steps are float64 channels: integers are exact up to 2^53
MAX_STEP = 2**53
TWO_PI = 2.0 * math.pi
REFERENCE_CHANNELS_OMEGA = [*REFERENCE_CHANNELS, "omega"]
_RUN_ID = re.compile(r"^[A-Za-z0-9_]{0,64}$")


class Rejected(ValueError):
    """A message that must not reach a core: ``counter`` is the node's counter for it."""

    def __init__(self, counter: str, text: str):
        super().__init__(text)
        self.counter = counter


def check_run_id(run_id) -> str:
    """A run id: up to 64 letters, digits or '_' ('' for none); ValueError otherwise."""
    if not isinstance(run_id, str) or not _RUN_ID.match(run_id):
        raise ValueError(f"must be up to 64 letters, digits or '_', got {run_id!r}")
    return run_id


def run_frame(run_id: str, frame: str) -> str:
    """The frame id of a run's messages: the run id as the frame's prefix (tf_prefix style)."""
    return f"{run_id}/{frame}" if run_id else frame


def expected_frame(run_id: str, frame: str) -> str | None:
    """The frame id a node insists on: the run's (None without a run id: any)."""
    return run_frame(run_id, frame) if run_id else None


def check_frame(frame_id: str, expected: str | None) -> None:
    """Rejected (``foreign_messages``) unless the frame id is ``expected`` (None: any)."""
    if expected is not None and frame_id != expected:
        raise Rejected(FOREIGN, f"frame '{frame_id[:80]}' is not this run's '{expected}'")


def step_of(x: float, what: str) -> int:
    """A step channel as an int: finite, integral, in [0, 2^53); else Rejected."""
    if not (math.isfinite(x) and 0 <= x < MAX_STEP and x == int(x)):
        raise Rejected(BAD, f"{what}: step must be an integer >= 0, got {x!r}")
    return int(x)


def _values(names: Sequence[str], values, layouts: Sequence[list[str]], what: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    names = names if isinstance(names, list) else list(names)
    if v.shape != (len(names),) or not any(names == layout for layout in layouts):
        shown = list(names)[:12]
        raise Rejected(BAD, f"{what}: layout {shown} ({v.size} values) is not {layouts[0]}")
    return v


def _within(
    v: Sequence[float], limits: Sequence[float], channels: Sequence[str], what: str
) -> None:
    """|v_i| <= limits_i for every channel (NaN fails too), else Rejected naming the first.
    Python floats: a message has a handful of channels, and numpy's error-state and
    reductions cost ~10 us a message on every step."""
    for i, (x, limit) in enumerate(zip(v, limits, strict=True)):
        if not abs(x) <= limit:  # NaN: False
            raise Rejected(
                BAD,
                f"{what}: channel '{channels[i]}' must be finite, |x| <= {limit:.6g}, got {x!r}",
            )


def _time(t: float, k: int, bounds: SignalBounds, what: str) -> None:
    if not abs(t - k * bounds.T_s) <= 0.5 * bounds.T_s:
        raise Rejected(BAD, f"{what}: t = {t!r} s is not the time of step {k}")


def measurement(names: Sequence[str], values, bounds: SignalBounds) -> Measurement:
    """A ``/<dg>/measurement`` (MEASUREMENT_CHANNELS: step, t, v_dq, i_f_dq, i_o_dq, theta)."""
    v = _values(names, values, [MEASUREMENT_CHANNELS], "measurement")
    x = v.tolist()
    k = step_of(x[0], "measurement")
    _time(x[1], k, bounds, "measurement")
    b = bounds
    limits = (math.inf, math.inf, b.v_abs, b.v_abs, b.i_abs, b.i_abs, b.i_abs, b.i_abs, TWO_PI)
    _within(x, limits, MEASUREMENT_CHANNELS, "measurement")
    return Measurement.from_values(v)


def command(
    names: Sequence[str], values, bounds: SignalBounds
) -> tuple[int, np.ndarray, float | None]:
    """A ``/<dg>/command``: (step, u [V], f [Hz] or None). Under droop the frequency channel
    is NaN while the controller has no droop reference yet (the plant keeps the last one)."""
    v = _values(names, values, [COMMAND_CHANNELS, COMMAND_CHANNELS_F], "command")
    x = v.tolist()
    k = step_of(x[0], "command")
    _within(x[1:3], (bounds.u_abs, bounds.u_abs), COMMAND_CHANNELS[1:], "command")
    if len(x) == 3:
        return k, v[1:3].copy(), None
    f = x[3]
    lo, hi = bounds.f_range
    if not (math.isnan(f) or lo <= f <= hi):
        raise Rejected(BAD, f"command: f must be in [{lo:g}, {hi:g}] Hz (or NaN), got {f!r}")
    return k, v[1:3].copy(), f


def reference(
    names: Sequence[str], values, bounds: SignalBounds
) -> tuple[np.ndarray, float | None]:
    """A reference set from outside (``v_d v_q`` [V], optional ``omega`` [rad/s]): inside
    the constraint set, the frame speed within the DG's band; (r, omega or None)."""
    v = _values(names, values, [REFERENCE_CHANNELS, REFERENCE_CHANNELS_OMEGA], "reference")
    _within(v[:2].tolist(), (bounds.v_ref_abs,) * 2, REFERENCE_CHANNELS, "reference")
    if v.size == 2:
        return v[:2].copy(), None
    omega = float(v[2])
    lo, hi = bounds.omega_range
    if not lo <= omega <= hi:
        raise Rejected(BAD, f"reference: omega must be in [{lo:g}, {hi:g}] rad/s, got {omega!r}")
    return v[:2].copy(), omega


def droop_reference(names: Sequence[str], values, bounds: SignalBounds) -> DroopReference:
    """The droop node's reference of one step (DROOP_REFERENCE_CHANNELS)."""
    v = _values(names, values, [DROOP_REFERENCE_CHANNELS], "droop reference")
    k = step_of(v[0], "droop reference")
    b = bounds
    limits = (math.inf, b.v_abs, b.v_abs, b.omega_range[1], b.f_range[1], *[b.p_abs] * 4)
    _within(v.tolist(), limits, DROOP_REFERENCE_CHANNELS, "droop reference")
    if not (b.omega_range[0] <= v[3] and b.f_range[0] <= v[4]):
        raise Rejected(BAD, f"droop reference: omega {v[3]!r}, f {v[4]!r} below the DG's band")
    v = v.copy()
    extras = {"p": float(v[5]), "q": float(v[6]), "p_filt": float(v[7]), "q_filt": float(v[8])}
    return DroopReference(k, v[1:3], float(v[3]), float(v[4]), extras)
