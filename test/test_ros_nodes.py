"""The ROS nodes spun in-process in one executor: same numbers as --mode inprocess,
lockstep over several DGs, the timeouts, and parameter validation."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: ROS node tests skipped")

from rclpy.parameter import Parameter  # noqa: E402

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.control.record_row import TIMING_FIELDS  # noqa: E402
from lrmpc_ros.ros_common.params import ParameterError  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros


def assert_records_equal(a, b):
    """Two RunRecords hold the same numbers, bit for bit (NaN where NaN)."""
    assert sorted(a.dgs) == sorted(b.dgs)
    for dg in a.dgs:
        assert sorted(a.dgs[dg]) == sorted(b.dgs[dg]), dg
        for key, x in a.dgs[dg].items():
            if key in TIMING_FIELDS:
                continue
            y = b.dgs[dg][key]
            assert x.shape == y.shape, (dg, key, x.shape, y.shape)
            assert np.array_equal(x, y, equal_nan=True), (dg, key, np.nanmax(np.abs(x - y)))
    assert sorted(a.fine) == sorted(b.fine)
    for key, x in a.fine.items():
        assert np.array_equal(x, b.fine[key], equal_nan=True), key
    assert a.events == b.events
    meta_a = {k: v for k, v in a.meta.items() if k != "mode"}
    meta_b = {k: v for k, v in b.meta.items() if k != "mode"}
    assert meta_a == meta_b


@pytest.mark.parametrize("controller", ["pi", "lrmpc"])
def test_nodes_reproduce_inprocess_bit_for_bit(ros_spin, data_dir, controller):
    path = data_dir / "ros-short.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, controller)
    ref, _ = run_inprocess(sc, controller, 3, settings, progress=False)
    run = ros_spin(path, controller, seed=3, settings=settings)
    assert run.info["rows_missing"] == {"dg1": 0}
    assert run.record.meta["mode"] == "ros"
    assert_records_equal(run.record, ref)
    assert run.collector.done is not None


def test_lockstep_two_dgs(ros_spin, data_dir):
    path = data_dir / "ros-two-dg.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, "pi")
    ref, _ = run_inprocess(sc, "pi", 0, settings, progress=False)
    run = ros_spin(path, "pi", settings=settings)
    assert_records_equal(run.record, ref)
    # dg2 tracks its own reference (480 V) from the scenario, not the params file's
    assert run.record.dgs["dg2"]["r"][0].tolist() == [480.0, 0.0]


def test_plant_times_out_and_holds_without_controllers(ros_spin, data_dir):
    """No controller at all: every step times out, the previous command is held and
    counted as missed; the run still ends (never a deadlock)."""
    path = data_dir / "ros-short.yaml"
    run = ros_spin(
        path,
        "pi",
        skip=("/dg1/lrmpc", "/dg1/gp_estimator"),
        overrides={"/plant_sim": {"timeout_s": 0.002}},
        timeout_s=60,
    )
    done = {kv.key: kv.value for kv in run.collector.done.values}
    assert done["missed.dg1"] == "200" and done["steps"] == "200"
    assert run.record.dgs["dg1"]["missed"].sum() == 200
    assert np.all(run.record.dgs["dg1"]["status"] == 4)  # status 'missed' placeholders


def test_controller_proceeds_without_estimate_after_timeout(ros_spin, data_dir):
    """No GP node: from k = 1 on the controller waits estimate_timeout_s, then computes
    without the estimate (flagged); the run completes with every step computed."""
    path = data_dir / "ros-short.yaml"
    run = ros_spin(
        path,
        "pi",
        skip=("/dg1/gp_estimator",),
        overrides={"/dg1/lrmpc": {"estimate_timeout_s": 0.002}},
    )
    from lrmpc_ros.apps.orchestrator.rebuild import node_flags

    flags = node_flags(run.collector)["dg1"]
    assert flags["estimate_timeout"] == 199 and flags["estimate_used"] == 0
    assert run.record.dgs["dg1"]["missed"].sum() == 0
    assert np.isnan(run.record.dgs["dg1"]["gp_mean"]).all()


# --- parameters ------------------------------------------------------------------------
def _params(**kw):
    return [Parameter(k, value=v) for k, v in kw.items()]


@pytest.mark.parametrize(
    "node, params, name",
    [
        ("lrmpc", {"controller": "foo"}, "controller"),
        ("lrmpc", {"estimate_timeout_s": -1.0}, "estimate_timeout_s"),
        ("lrmpc", {"reference.v_d": 1e6}, "reference.v_d"),
        ("lrmpc", {"model.L_f": 0.0}, "model.L_f"),
        ("lrmpc", {"controller": "pi", "pi.f_current_hz": -3.0}, "pi.f_current_hz"),
        ("plant", {"mode": "bogus"}, "mode"),
        ("plant", {"scenario": "no-such-scenario"}, "scenario"),
        ("plant", {"timeout_s": 0.0}, "timeout_s"),
        ("gp", {"window": -5}, "window"),
    ],
)
def test_bad_parameter_at_startup_names_it(ros_context, node, params, name):
    from lrmpc_ros.nodes.gp_node import GPEstimatorNode
    from lrmpc_ros.nodes.lrmpc_node import LrmpcNode
    from plant_sim_node.node import PlantSimNode

    cls = {"lrmpc": LrmpcNode, "plant": PlantSimNode, "gp": GPEstimatorNode}[node]
    with pytest.raises((ParameterError, ValueError), match=name.replace(".", r"\.")):
        cls(context=ros_context, namespace="/dg1", parameter_overrides=_params(**params))


def test_parameter_changes_are_validated(ros_context):
    from lrmpc_ros.nodes.lrmpc_node import LrmpcNode

    node = LrmpcNode(
        context=ros_context,
        namespace="/dg1",
        parameter_overrides=_params(controller="pi", **{"pi.f_current_hz": 1500.0}),
    )
    try:
        ok = node.set_parameters([Parameter("reference.v_d", value=480.0)])[0]
        assert ok.successful and node.r.tolist() == [480.0, 0.0]
        bad = node.set_parameters([Parameter("reference.v_d", value=math.nan)])[0]
        assert not bad.successful and "reference.v_d" in bad.reason  # ROS range check or ours
        assert node.r.tolist() == [480.0, 0.0]
        ro = node.set_parameters([Parameter("controller", value="mpc")])[0]
        assert not ro.successful and "read-only" in ro.reason.lower()
        core = node.set_parameters([Parameter("pi.f_current_hz", value=900.0)])[0]
        assert not core.successful and "pi.f_current_hz" in core.reason
        t = node.set_parameters([Parameter("estimate_timeout_s", value=0.25)])[0]
        assert t.successful and node.join.timeout_s == 0.25
        neg = node.set_parameters([Parameter("estimate_timeout_s", value=-0.25)])[0]
        assert not neg.successful and "estimate_timeout_s" in neg.reason
    finally:
        node.destroy_node()


def test_node_process_exits_nonzero_naming_the_parameter(ros_domain):
    """The console script of a node: a bad value -> exit code 2, a line naming it."""
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "lrmpc_ros.nodes.lrmpc_node",
            "--ros-args",
            "-r",
            "__ns:=/dg1",
            "-p",
            "controller:=foo",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert "parameter 'controller' must be one of" in p.stderr


class ListTap:
    """A stand-in for a rosbag2 writer on the orchestrator's hook."""

    def __init__(self):
        self.seen: list[tuple[str, str, bytes]] = []
        self.offered: dict[str, list] = {}
        self.closed = False

    def topics(self):
        return [
            ("/dg1/measurement", "sensor_msgs/msg/JointState"),
            ("/dg1/controller_status", "sensor_msgs/msg/JointState"),
            ("/dg1/plant_truth", "sensor_msgs/msg/JointState"),
            ("/clock", "rosgraph_msgs/msg/Clock"),
        ]

    def add_topic(self, topic, msgtype, offered_qos):
        assert topic not in self.offered and not any(t == topic for t, _, _ in self.seen)
        self.offered[topic] = list(offered_qos)

    def write(self, topic, msgtype, data, t_ns):
        assert isinstance(data, bytes) and t_ns > 0
        self.seen.append((topic, msgtype, data))


def test_recording_hook_gets_the_wire_bytes_with_the_offered_qos(ros_spin, data_dir):
    """The taps get what they ask for as it came off the wire (rosbags' strict decoder
    takes every message: no re-serialized padding), each topic announced first with its
    publishers' QoS; the collection's own blocks only once it took them."""
    from rclpy.qos import ReliabilityPolicy
    from rosbags.typesys import Stores, get_typestore

    tap = ListTap()
    run = ros_spin(data_dir / "ros-short.yaml", "pi", taps=[tap])
    count = {t: sum(t == s for s, _, _ in tap.seen) for t, _ in tap.topics()}
    assert count["/dg1/measurement"] == 200
    assert count["/dg1/plant_truth"] == 20
    # blocks of 10 rows, and a shorter one after a stall of 50 ms (test_ros_orchestrator)
    assert 20 <= count["/dg1/controller_status"] <= 200
    assert count["/clock"] >= 1  # best effort: some may be dropped
    ts = get_typestore(Stores.ROS2_JAZZY)
    for topic, msgtype, data in tap.seen:
        msg = ts.deserialize_cdr(data, msgtype)
        if topic == "/dg1/measurement":
            assert msg.header.frame_id == f"{run.run_id}/dg1/dq"
    (meas,) = tap.offered["/dg1/measurement"]  # the plant, its one publisher
    assert meas.reliability == ReliabilityPolicy.RELIABLE
    (clock,) = tap.offered["/clock"]
    assert clock.reliability == ReliabilityPolicy.BEST_EFFORT


def test_recording_survives_bytes_that_are_no_message(ros_spin, data_dir):
    """With a tap the recorded topics are subscribed raw and decoded by the collector: bytes
    that decode into no JointState are refused and counted, never raised into the run."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.ros_common import qos

    def garbage(ctx, run_id):
        node = Node("garbage_source", context=ctx)
        pub = node.create_publisher(JointState, "/dg1/plant_truth", qos.RECORD)
        node.create_timer(0.01, lambda: pub.publish(b"\x00\x01\x00\x00garbage"))
        return [node]

    tap = ListTap()
    run = ros_spin(data_dir / "ros-short.yaml", "pi", taps=[tap], extra_nodes=garbage)
    assert run.collector.bad >= 1
    truth = [data for t, _, data in tap.seen if t == "/dg1/plant_truth"]
    assert len(truth) == 20 and all(b"garbage" not in d for d in truth)


def test_free_running_mode_completes(ros_spin, data_dir):
    """Free-running plant on a wall timer: the run completes at the set real-time factor;
    a command that is late is held (counted), never waited for."""
    run = ros_spin(
        data_dir / "ros-short.yaml",
        "pi",
        overrides={"/plant_sim": {"mode": "free", "real_time_factor": 0.05}},
    )
    done = {kv.key: kv.value for kv in run.collector.done.values}
    assert done["mode"] == "free" and done["steps"] == "200"
    assert 0.05 * 200 * 250e-6 / 0.05 * 0.8 < run.wall_s  # not faster than the set pace
    assert run.record.dgs["dg1"]["missed"].sum() == int(done["missed.dg1"])


def test_reference_topic_sets_the_reference(ros_context):
    """/<dg>/reference (the droop layer's input) from a default-QoS publisher."""
    import time

    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.nodes.lrmpc_node import LrmpcNode
    from lrmpc_ros.ros_common.node import make_executor

    node = LrmpcNode(
        context=ros_context, namespace="/dg1", parameter_overrides=_params(controller="pi")
    )
    src = Node("ref_source", context=ros_context)
    pub = src.create_publisher(JointState, "/dg1/reference", 10)
    ex = make_executor(ros_context)
    ex.add_node(node)
    ex.add_node(src)
    try:
        deadline = time.monotonic() + 20
        while node.r.tolist() != [470.0, 5.0]:
            pub.publish(JointState(name=["v_d", "v_q"], position=[470.0, 5.0]))
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, "reference never applied"
        pub.publish(JointState(name=["v_d"], position=[1.0]))  # malformed: ignored, counted
        while node.counts["bad_messages"] == 0:
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline
        assert node.r.tolist() == [470.0, 5.0]
    finally:
        ex.shutdown()
        node.destroy_node()
        src.destroy_node()
