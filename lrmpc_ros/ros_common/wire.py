"""The nodes' wire format: named numeric vectors in ``sensor_msgs/JointState``.

Only standard message types are used. A vector of named channels travels as a
JointState: ``header.stamp`` = simulated time (of the first step, for a block),
``header.frame_id`` = the frame of the values (``dg1/dq``: synchronous dq frame of DG 1),
``name[i]`` = channel name, ``position[i]`` = its value (float64, so every number crosses
the wire bit for bit; integers are exact below 2^53). ``velocity`` and ``effort`` are
empty.

This module is the JointState part only: :class:`JointStateWriter` puts (names, values)
into a reused message, :func:`values_of` reads them back, :func:`stamp` converts times.
It decodes the fixed layouts of :mod:`lrmpc_ros.common.signals` (measurement, command,
references); the names/values codecs of rows and blocks (:mod:`lrmpc_ros.common.codec`)
and of the GP estimate (:mod:`lrmpc_ros.nodes.estimate_codec`) know nothing of ROS.
Units are tabulated in docs/ros.md.
"""

from __future__ import annotations

import array
import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from lrmpc_ros.common.signals import (
    COMMAND_CHANNELS,
    COMMAND_CHANNELS_F,
    DROOP_REFERENCE_CHANNELS,
    MEASUREMENT_CHANNELS,
    DroopReference,
    Measurement,
)

_NS = 1_000_000_000


def stamp(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time, rounded to the nanosecond."""
    ns = int(round(t * _NS))
    return Time(sec=ns // _NS, nanosec=ns % _NS)


def stamp_seconds(st: Time) -> float:
    return st.sec + st.nanosec * 1e-9


def _as_double_array(values) -> array.array:
    a = np.ascontiguousarray(values, dtype=np.float64)
    return array.array("d", a.tobytes())


def values_of(msg: JointState) -> np.ndarray:
    """The position array of a JointState as float64 (zero-copy view)."""
    return np.frombuffer(msg.position, dtype=np.float64)


class JointStateWriter:
    """Reuses one JointState per publisher (publish serialises it immediately)."""

    def __init__(self, frame_id: str, names: Sequence[str] | None = None):
        self.msg = JointState()
        self.msg.header.frame_id = frame_id
        if names is not None:
            self.msg.name = list(names)

    def fill(self, t: float, values, names: Sequence[str] | None = None) -> JointState:
        m = self.msg
        m.header.stamp = stamp(t)
        if names is not None and names is not m.name:
            m.name = names if isinstance(names, list) else list(names)
        m.position = _as_double_array(values)
        return m


def decode_measurement(msg: JointState) -> Measurement:
    """A /<dg>/measurement message (MEASUREMENT_CHANNELS); ValueError on another layout."""
    v = values_of(msg)
    if msg.name[:1] != ["step"] or len(v) != len(MEASUREMENT_CHANNELS):
        raise ValueError(f"measurement layout {list(msg.name)} != {MEASUREMENT_CHANNELS}")
    return Measurement.from_values(v)


def decode_command(msg: JointState) -> tuple[int, np.ndarray, float | None]:
    """(step, u, f): f [Hz] the DG's frame frequency of that step, None without droop."""
    v = values_of(msg)
    if len(v) == 3:
        return int(v[0]), v[1:3].copy(), None
    if len(v) == 4 and msg.name[3:4] == ["f"]:
        return int(v[0]), v[1:3].copy(), float(v[3])
    raise ValueError(
        f"command layout {list(msg.name)} != {COMMAND_CHANNELS} or {COMMAND_CHANNELS_F}"
    )


def decode_droop_reference(msg: JointState) -> DroopReference:
    v = values_of(msg)
    if list(msg.name) != DROOP_REFERENCE_CHANNELS:
        raise ValueError(f"droop reference layout {list(msg.name)} != {DROOP_REFERENCE_CHANNELS}")
    v = v.copy()
    if not np.all(np.isfinite(v)):
        raise ValueError(f"reference must be finite, got {v.tolist()}")
    return DroopReference(
        int(v[0]),
        v[1:3],
        float(v[3]),
        float(v[4]),
        {"p": float(v[5]), "q": float(v[6]), "p_filt": float(v[7]), "q_filt": float(v[8])},
    )


def decode_reference(msg: JointState) -> tuple[np.ndarray, float | None]:
    """(r = [v_d*, v_q*], omega or None); ValueError on a bad message."""
    vals = dict(zip(msg.name, values_of(msg).tolist(), strict=False))
    try:
        r = np.array([vals["v_d"], vals["v_q"]], dtype=float)
    except KeyError:
        raise ValueError(f"reference needs channels v_d, v_q; got {list(msg.name)}") from None
    omega = vals.get("omega")
    if not np.all(np.isfinite(r)) or (omega is not None and not math.isfinite(omega)):
        raise ValueError(f"reference must be finite, got {vals}")
    return r, omega
