"""Message conversions of the ROS nodes: every number crosses bit for bit."""

from __future__ import annotations

import array
import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: ROS message tests skipped")

from sensor_msgs.msg import JointState  # noqa: E402

from lrmpc_ros.common import codec, signals
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.inbound import Rejected
from lrmpc_ros.ros_common import wire

pytestmark = pytest.mark.ros

BOUNDS = SignalBounds.of(DGParameters())
FRAME = "0123abcd/dg1/dq"


def _joint_state(names, values, frame=FRAME) -> JointState:
    m = JointState()
    m.header.frame_id = frame
    m.name = list(names)
    m.position = array.array("d", np.asarray(values, dtype=np.float64).tobytes())
    return m


def _msg(names, values, frame=FRAME) -> wire.ReadJointState:
    """A message as a node reads it: rclpy's serialisation, read raw."""
    from rclpy.serialization import serialize_message

    return wire.JointStateReader().read(serialize_message(_joint_state(names, values, frame)))


def test_stamp_roundtrip():
    for k in (0, 1, 3999, 123456):
        t = k * 250e-6
        st = wire.stamp(t)
        assert st.sec * 10**9 + st.nanosec == round(t * 1e9)


def test_measurement_roundtrip():
    from lrmpc_ros.common.signals import Measurement

    v = np.array([489.123456789, -0.1]), np.array([1.0 / 3.0, 2e-17]), np.array([-5.5, math.pi])
    m = Measurement(17, 17 * 250e-6, *v, 0.7)
    back = wire.decode_measurement(_msg(signals.MEASUREMENT_CHANNELS, m.values()), BOUNDS, FRAME)
    assert back.k == 17 and back.t == m.t and back.theta == m.theta
    assert back.x.tobytes() == m.x.tobytes() and back.i_o_dq.tobytes() == m.i_o_dq.tobytes()


def test_row_codec_roundtrip_and_blocks():
    rows = [
        {
            "k": k,
            "t": k * 250e-6,
            "x_meas": np.arange(4) + k / 7,
            "status": 0,
            "gp_mean": np.array([np.nan, 1e-300]),
            "margin.v_d": 0.5 * k,
        }
        for k in range(5)
    ]
    c = codec.RowCodec()
    names, values = c.encode(codec.stack_rows(rows))
    assert names[:5] == [f"k[{j}]" for j in range(5)] and codec.block_length(names) == 5
    assert "x_meas[4,3]" in names and "margin.v_d[0]" in names
    back = codec.unstack_rows(c.decode(names, values))
    assert len(back) == 5
    for a, b in zip(rows, back, strict=True):
        assert list(a) == list(b)
        for key in a:
            np.testing.assert_array_equal(np.asarray(a[key], float), np.asarray(b[key], float))


def test_block_writer_splits_on_layout_change():
    sent = []
    w = codec.BlockWriter(3, lambda t0, names, values: sent.append((t0, names, values)))
    for k in range(4):
        w.add(k * 1.0, {"k": k, "a": np.zeros(2)})
    w.add(4.0, {"k": 4, "a": np.zeros(3)})  # a new layout flushes the pending row first
    w.flush()
    assert [codec.block_length(n) for _, n, _ in sent] == [3, 1, 1]
    assert [t0 for t0, _, _ in sent] == [0.0, 3.0, 4.0]


def test_gp_estimate_crosses_the_wire_bit_for_bit():
    """Encoded, serialised as the GP node sends it, read back by rclpy and decoded: the
    controller's GPPrediction is the estimator's, value for value."""
    from rclpy.serialization import deserialize_message
    from test_estimate_codec import assert_same_prediction

    from lrmpc_ros.control.factory import make_estimator
    from lrmpc_ros.nodes.estimate_codec import EstimateDecoder, EstimateEncoder

    est = make_estimator({"refit_interval": 0})
    rng = np.random.default_rng(1)
    enc, dec = EstimateEncoder(), EstimateDecoder()
    writer, reader = wire.JointStateSerializer("dg1/dq"), wire.JointStateReader()
    try:
        for k in range(40):
            pred = est.make_step(k, np.array([300.0, -20.0]) + rng.normal(0, 1, 2))
            names, values = enc.encode(k + 1, pred)
            sent = writer.fill((k + 1) * 250e-6, values, names)
            got = deserialize_message(sent, JointState)
            assert got.name == names and got.position.tobytes() == values.tobytes()
            read = reader.read(sent)
            step, back = dec.decode(read.name, read.values)
            assert step == k + 1
            assert_same_prediction(pred, back)
    finally:
        est.close()


def test_reference_decoding():
    r, omega = wire.decode_reference(_msg(["v_d", "v_q"], [480.0, 1.0]), BOUNDS, FRAME)
    assert r.tolist() == [480.0, 1.0] and omega is None
    with pytest.raises(ValueError, match=r"\['v_d', 'v_q'\]"):
        wire.decode_reference(_msg(["v_d"], [480.0]), BOUNDS, FRAME)
    with pytest.raises(ValueError, match="finite"):
        wire.decode_reference(_msg(["v_d", "v_q"], [math.nan, 0.0]), BOUNDS, FRAME)


def test_a_message_of_another_run_is_refused_as_foreign_and_any_frame_without_a_run():
    msg = _msg(["v_d", "v_q"], [480.0, 1.0], frame="ffff0000/dg1/dq")
    with pytest.raises(Rejected, match="not this run's") as exc:
        wire.decode_reference(msg, BOUNDS, FRAME)
    assert exc.value.counter == "foreign_messages"
    r, _ = wire.decode_reference(msg, BOUNDS, None)  # a standalone node: any frame
    assert r.tolist() == [480.0, 1.0]


def test_command_with_frequency_and_droop_reference_round_trip():
    from droop_node.config import droop_config
    from droop_node.droop import DroopController

    cmd = wire.decode_command(_msg(signals.COMMAND_CHANNELS, [3.0, 1.5, -2.5]), BOUNDS, FRAME)
    step, u, f = cmd
    assert (step, u.tolist(), f) == (3, [1.5, -2.5], None)
    step, u, f = wire.decode_command(
        _msg(signals.COMMAND_CHANNELS_F, [4.0, 1.0, 2.0, 59.9123456789]), BOUNDS, FRAME
    )
    assert (step, u.tolist(), f) == (4, [1.0, 2.0], 59.9123456789)
    with pytest.raises(ValueError, match="command: layout"):
        wire.decode_command(_msg(["step", "u_d", "u_q", "x"], [0.0, 0.0, 0.0, 0.0]), BOUNDS, FRAME)
    core = DroopController(
        droop_config("dg1", None, None, {"m": 0.6, "n": 0.5, "virtual_resistance_pu_per_m": 0.25})
    )
    d = core.make_step([489.9, 1.3], [120.7, -33.1])
    ref = wire.decode_droop_reference(
        _msg(signals.DROOP_REFERENCE_CHANNELS, signals.droop_reference_values(7, d)), BOUNDS, FRAME
    )
    assert ref.k == 7 and np.array_equal(ref.r, d.v_ref)
    assert (ref.omega, ref.f_hz) == (d.omega, d.f_hz)  # bit for bit
    assert ref.row == {
        "p": d.p,
        "q": d.q,
        "p_filt": d.p_filtered,
        "q_filt": d.q_filtered,
        "f_hz": d.f_hz,
    }
    with pytest.raises(ValueError, match="droop reference: layout"):
        wire.decode_droop_reference(_msg(["v_d", "v_q"], [1.0, 2.0]), BOUNDS, FRAME)


def test_serializer_bytes_are_what_rmw_sends_for_the_same_message(ros_context):
    """JointStateSerializer (what every node publishes) against rmw_fastrtps's own
    serialisation of the same JointState, taken raw from the wire: the same bytes, for
    frame ids and names of every length modulo the CDR alignments, and no values."""
    from rclpy.node import Node

    from lrmpc_ros.ros_common import qos
    from lrmpc_ros.ros_common.node import make_executor

    node = Node("serializer_check", context=ros_context)
    taken: list[bytes] = []
    node.create_subscription(
        JointState, "wire_check", lambda b: taken.append(bytes(b)), qos.LOCKSTEP_IN, raw=True
    )
    pub = node.create_publisher(JointState, "wire_check", qos.LOCKSTEP)
    executor = make_executor(context=ros_context)
    executor.add_node(node)
    rng = np.random.default_rng(3)
    try:
        for frame in ("", "a", "dg1/dq", "0123abcd/dg1/dq", "0123abcde/dg1/dq"):
            for n_names in (0, 1, 5, 13):
                names = [f"c{'x' * i}[{i}]" for i in range(n_names)]
                values = rng.normal(0.0, 1e3, size=n_names)
                t = float(rng.uniform(0.0, 5.0))
                msg = _joint_state(names, values, frame)
                msg.header.stamp = wire.stamp(t)
                taken.clear()
                pub.publish(msg)
                end = time.monotonic() + 5.0
                while not taken and time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                assert taken, "no message taken"
                mine = wire.JointStateSerializer(frame, names).fill(t, values)
                assert mine == taken[0], (frame, names)
        again = wire.JointStateSerializer(FRAME)
        first = again.fill(0.5, [1.0, 2.0], ["a", "b"])
        assert again.fill(0.5, [1.0, 2.0]) == first  # the names kept
        assert again.fill(0.5, [], []) != first
    finally:
        executor.shutdown()
        node.destroy_node()


def test_reader_equals_rclpy_deserialisation_and_keeps_names_while_they_repeat():
    """JointStateReader against rclpy's own deserialisation, on bytes from rclpy's
    serialize_message (whose padding bytes are not zero) and from JointStateSerializer."""
    from rclpy.serialization import deserialize_message, serialize_message

    rng = np.random.default_rng(7)
    reader = wire.JointStateReader()
    layouts = [[], ["k"], list(signals.MEASUREMENT_CHANNELS), [f"x[{i}]" for i in range(37)]]
    for i in range(40):
        names = layouts[i % 4]
        frame = ("", "dg1/dq", FRAME)[i % 3]
        values = rng.normal(0.0, 1e3, size=len(names))
        for data in (
            serialize_message(_joint_state(names, values, frame)),
            wire.JointStateSerializer(frame, names).fill(0.25 * i, values),
        ):
            ref = deserialize_message(data, JointState)
            got = reader.read(data)
            assert got.frame_id == ref.header.frame_id and got.name == list(ref.name)
            assert got.values.dtype == np.float64 and got.values.tobytes() == values.tobytes()
            assert not got.values.flags.writeable
    # one layout and frame repeated: the same list, not parsed again
    serializer = wire.JointStateSerializer(FRAME, layouts[3])
    first = reader.read(serializer.fill(0.0, np.ones(37))).name
    for i in range(1, 5):
        assert reader.read(serializer.fill(i, np.ones(37))).name is first
    assert first == layouts[3]


def test_reader_refuses_malformed_bytes_with_value_error_only():
    """Untrusted bytes (truncated, lengths past the end, random) raise ValueError, never
    anything else: a node counts them as bad messages and goes on (issue 10)."""
    rng = np.random.default_rng(8)
    good = wire.JointStateSerializer(FRAME, list(signals.MEASUREMENT_CHANNELS)).fill(
        1.0, np.arange(9.0)
    )
    reader = wire.JointStateReader()
    reader.read(good)
    cases = [b"", b"\x00\x01\x00\x00", good[:-40], b"\x00\x00\x00\x00" + good[4:], "text"]
    for _ in range(300):
        mutated = bytearray(good)
        for j in rng.integers(0, len(good), size=int(rng.integers(1, 6))):
            mutated[j] = int(rng.integers(0, 256))
        cases.append(bytes(mutated[: int(rng.integers(4, len(good) + 1))]))
    cases.append(bytes(rng.integers(0, 256, size=300, dtype=np.uint8)))
    for data in cases:
        try:
            got = reader.read(data)
        except ValueError:
            continue
        assert isinstance(got, wire.ReadJointState)  # a well-formed prefix: read
