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


def _msg(names, values, frame=FRAME) -> JointState:
    m = JointState()
    m.header.frame_id = frame
    m.name = list(names)
    m.position = array.array("d", np.asarray(values, dtype=np.float64).tobytes())
    return m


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
    writer = wire.JointStateSerializer("dg1/dq")
    try:
        for k in range(40):
            pred = est.make_step(k, np.array([300.0, -20.0]) + rng.normal(0, 1, 2))
            names, values = enc.encode(k + 1, pred)
            sent = writer.fill((k + 1) * 250e-6, values, names)
            got = deserialize_message(sent, JointState)
            step, back = dec.decode(got.name, wire.values_of(got))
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
                msg = _msg(names, values, frame)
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
