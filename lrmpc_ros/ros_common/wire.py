"""The nodes' wire format: named numeric vectors in ``sensor_msgs/JointState``.

Only standard message types are used. A vector of named channels travels as a
JointState: ``header.stamp`` = simulated time (of the first step, for a block),
``header.frame_id`` = the frame of the values (``dg1/dq``: synchronous dq frame of DG 1),
prefixed with the run id under the orchestrator (``3f9c.../dg1/dq``, as tf_prefix names
one robot among several): a node takes only its own run's messages,
``name[i]`` = channel name, ``position[i]`` = its value (float64, so every number crosses
the wire bit for bit; integers are exact below 2^53). ``velocity`` and ``effort`` are
empty.

This module is the JointState part only, as CDR bytes both ways:
:class:`JointStateSerializer` turns (names, values) into the bytes a node publishes (the
bytes rmw would send, frame id and names serialised once per layout: rclpy's conversion
of a name list costs ~0.1 us a name, ~200 us for a plant_truth block) and
:class:`JointStateReader` reads what a raw subscription takes (names kept while their bytes
repeat, values a view of the bytes); :func:`stamp` converts times, :func:`channels` gives
(names, values) of a message of this run (its frame id checked).
The fixed layouts of :mod:`lrmpc_ros.common.signals` (measurement, command, references)
are decoded and checked by the ROS-free :mod:`lrmpc_ros.common.inbound`; the codecs of
rows and blocks (:mod:`lrmpc_ros.common.codec`) and of the GP estimate
(:mod:`lrmpc_ros.nodes.estimate_codec`) know nothing of ROS either.
Units are tabulated in docs/ros.md.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time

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


#: CDR encapsulation header: plain CDR, little endian (what rmw_fastrtps sends)
_CDR_LE = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_UINT32 = struct.Struct("<I")
#: velocity and effort: two empty sequences (their counts; no element alignment)
_EMPTY_TAIL = bytes(8)


def _pad(offset: int, align: int) -> bytes:
    return bytes(-offset % align)


def _cdr_string(text: str, offset: int) -> bytes:
    """A CDR string at payload ``offset``: alignment, length with the NUL, bytes, NUL."""
    raw = text.encode()
    pad = _pad(offset, 4)
    return pad + _UINT32.pack(len(raw) + 1) + raw + b"\x00"


class JointStateSerializer:
    """(t, values[, names]) -> the CDR bytes of the JointState {stamp t, ``frame_id``,
    names, position = values}, the bytes rmw_fastrtps sends for that message (test/
    test_ros_messages.py compares them), for ``Publisher.publish(bytes)``.

    Everything up to the position array (frame id, names) is serialised once per name
    list; a message is then its stamp, that prefix, the count and the values.
    """

    def __init__(self, frame_id: str, names: Sequence[str] | None = None):
        self._frame = _cdr_string(frame_id, 8)  # after the stamp (sec, nanosec)
        self._names: Sequence[str] | None = None
        self._set_names([] if names is None else list(names))

    def _set_names(self, names: Sequence[str]) -> None:
        parts = [self._frame]
        offset = 8 + len(self._frame)
        parts.append(_pad(offset, 4) + _UINT32.pack(len(names)))
        offset += len(parts[-1])
        for name in names:
            if not isinstance(name, str):
                raise ValueError(f"channel names must be str, got {type(name).__name__}")
            parts.append(_cdr_string(name, offset))
            offset += len(parts[-1])
        parts.append(_pad(offset, 4))
        offset += len(parts[-1])
        self._prefix = b"".join(parts)
        self._values_pad = _pad(offset + 4, 8)  # the doubles after the count, 8-aligned
        self._names = names

    def fill(self, t: float, values, names: Sequence[str] | None = None) -> bytes:
        """The message with stamp ``t`` [s], ``values`` (float64) and ``names`` (None: the
        last ones; the same list object again is not serialised again)."""
        if names is not None and names is not self._names:
            self._set_names(names)
        ns = int(round(t * _NS))
        v = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
        count = _UINT32.pack(v.shape[0])
        body = (self._values_pad + v.tobytes()) if v.shape[0] else b""
        stamp_bytes = _STAMP.pack(ns // _NS, ns % _NS)
        return b"".join((_CDR_LE, stamp_bytes, self._prefix, count, body, _EMPTY_TAIL))


class ReadJointState:
    """What a node reads of a JointState taken raw (:class:`JointStateReader`): its frame
    id, channel names (a list shared by the messages of one layout: do not modify) and
    values (a read-only float64 view of the message's bytes)."""

    __slots__ = ("frame_id", "name", "values")

    def __init__(self, frame_id: str, name: list[str], values: np.ndarray):
        self.frame_id, self.name, self.values = frame_id, name, values


def _malformed(what: str) -> ValueError:
    return ValueError(f"malformed JointState CDR: {what}")


class JointStateReader:
    """The CDR bytes of a JointState (a subscription with ``raw=True``) -> a
    :class:`ReadJointState`; ValueError if the bytes are not a little-endian CDR
    JointState (every length checked against the buffer).

    rclpy's own take builds the message field by field through its Python setters (~0.15 us
    a name: ~30 us for an estimate); here the names of a message whose name bytes equal
    the last one's are the last list, and the values are a view of the bytes.
    """

    def __init__(self) -> None:
        self._names_at = -1
        self._names_raw = b""
        self._names: list[str] = []

    def read(self, data: bytes) -> ReadJointState:
        if not isinstance(data, bytes) or len(data) < 28 or data[:2] != _CDR_LE[:2]:
            raise _malformed("not little-endian CDR of a JointState")
        payload = memoryview(data)[4:]
        size = len(payload)
        (length,) = _UINT32.unpack_from(payload, 8)
        end = 12 + length
        if length < 1 or end + 4 > size or payload[end - 1] != 0:
            raise _malformed("frame_id")
        try:
            frame_id = str(payload[12 : end - 1], "utf-8")
        except UnicodeDecodeError:
            raise _malformed("frame_id is not UTF-8") from None
        at = end + (-end % 4)
        raw = self._names_raw
        if at == self._names_at and payload[at : at + len(raw)] == raw:
            names, o = self._names, at + len(raw)
        else:
            names, o = self._read_names(payload, at)
        if o + 4 > size:
            raise _malformed("position")
        (count,) = _UINT32.unpack_from(payload, o)
        o += 4
        if count:
            o += -o % 8
        if o + 8 * count > size:
            raise _malformed("position")
        values = np.frombuffer(data, dtype="<f8", count=count, offset=4 + o)
        return ReadJointState(frame_id, names, values)

    def _read_names(self, payload: memoryview, at: int) -> tuple[list[str], int]:
        """The name sequence at ``at`` (remembered for the next message) and its end."""
        size = len(payload)
        if at + 4 > size:
            raise _malformed("name")
        (count,) = _UINT32.unpack_from(payload, at)
        if count > (size - at) // 8:  # each name takes at least 8 bytes
            raise _malformed("name count")
        o, names = at + 4, []
        for _ in range(count):
            o += -o % 4
            if o + 4 > size:
                raise _malformed("name")
            (length,) = _UINT32.unpack_from(payload, o)
            end = o + 4 + length
            if length < 1 or end > size or payload[end - 1] != 0:
                raise _malformed("name")
            try:
                names.append(str(payload[o + 4 : end - 1], "utf-8"))
            except UnicodeDecodeError:
                raise _malformed("a name is not UTF-8") from None
            o = end
        o += -o % 4
        self._names_at, self._names_raw, self._names = at, bytes(payload[at:o]), names
        return names, o


def channels(msg: ReadJointState, frame: str | None) -> tuple[list[str], np.ndarray]:
    """(names, values) of a message of this run (``frame``: the frame id expected, None:
    any, see :func:`lrmpc_ros.common.inbound.expected_frame`); Rejected
    (``foreign_messages``) if not."""
    check_frame(msg.frame_id, frame)
    return msg.name, msg.values


def decode_measurement(msg: ReadJointState, bounds: SignalBounds, frame: str | None) -> Measurement:
    """A /<dg>/measurement message, checked (:func:`lrmpc_ros.common.inbound.measurement`)."""
    return inbound.measurement(*channels(msg, frame), bounds)


def decode_command(
    msg: ReadJointState, bounds: SignalBounds, frame: str | None
) -> tuple[int, np.ndarray, float | None]:
    """(step, u, f): f [Hz] the DG's frame frequency of that step, None without droop."""
    return inbound.command(*channels(msg, frame), bounds)


def decode_droop_reference(
    msg: ReadJointState, bounds: SignalBounds, frame: str | None
) -> DroopReference:
    return inbound.droop_reference(*channels(msg, frame), bounds)


def decode_reference(
    msg: ReadJointState, bounds: SignalBounds, frame: str | None
) -> tuple[np.ndarray, float | None]:
    """(r = [v_d*, v_q*], omega or None) of a reference set from outside."""
    return inbound.reference(*channels(msg, frame), bounds)
