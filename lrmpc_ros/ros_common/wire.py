"""The nodes' wire format: named numeric vectors in ``sensor_msgs/JointState``.

Only standard message types are used. A vector of named channels travels as a
JointState: ``header.stamp`` = simulated time (of the first step, for a block),
``header.frame_id`` = the frame of the values (``dg1/dq``: synchronous dq frame of DG 1),
prefixed with the run id under the orchestrator (``3f9c.../dg1/dq``, as tf_prefix names
one robot among several): a node takes only its own run's messages,
``name[i]`` = channel name, ``position[i]`` = its value (float64, so every number crosses
the wire bit for bit; integers are exact below 2^53). ``velocity`` and ``effort`` are
empty.

This module is the JointState part only: :class:`JointStateWriter` puts (names, values)
into a reused message, :func:`values_of` reads them back, :func:`stamp` converts times,
:func:`channels` gives (names, values) of a message of this run (its frame id checked).
The fixed layouts of :mod:`lrmpc_ros.common.signals` (measurement, command, references)
are decoded and checked by the ROS-free :mod:`lrmpc_ros.common.inbound`; the codecs of
rows and blocks (:mod:`lrmpc_ros.common.codec`) and of the GP estimate
(:mod:`lrmpc_ros.nodes.estimate_codec`) know nothing of ROS either.
Units are tabulated in docs/ros.md.
"""

from __future__ import annotations

import array
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from lrmpc_ros.common import inbound
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.inbound import check_frame
from lrmpc_ros.common.signals import DroopReference, Measurement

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


def channels(msg: JointState, frame: str | None) -> tuple[list[str], np.ndarray]:
    """(names, values) of a message of this run (``frame``: the frame id expected, None:
    any, see :func:`lrmpc_ros.common.inbound.expected_frame`); Rejected
    (``foreign_messages``) if not."""
    check_frame(msg.header.frame_id, frame)
    return msg.name, values_of(msg)


def decode_measurement(msg: JointState, bounds: SignalBounds, frame: str | None) -> Measurement:
    """A /<dg>/measurement message, checked (:func:`lrmpc_ros.common.inbound.measurement`)."""
    return inbound.measurement(*channels(msg, frame), bounds)


def decode_command(
    msg: JointState, bounds: SignalBounds, frame: str | None
) -> tuple[int, np.ndarray, float | None]:
    """(step, u, f): f [Hz] the DG's frame frequency of that step, None without droop."""
    return inbound.command(*channels(msg, frame), bounds)


def decode_droop_reference(
    msg: JointState, bounds: SignalBounds, frame: str | None
) -> DroopReference:
    return inbound.droop_reference(*channels(msg, frame), bounds)


def decode_reference(
    msg: JointState, bounds: SignalBounds, frame: str | None
) -> tuple[np.ndarray, float | None]:
    """(r = [v_d*, v_q*], omega or None) of a reference set from outside."""
    return inbound.reference(*channels(msg, frame), bounds)
