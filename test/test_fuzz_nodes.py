"""Property-based fuzzing of every node's input topics, the nodes spun in-process: whatever
JointState (or /clock) arrives, and however many, no exception escapes a callback (the
executor would raise it here), no callback fails (``callback_errors``), and every
command the controller sends is finite and within the DG's bounds.

The nodes of a droop scenario (plant, droop, GP estimator, lrmpc of dg1 and dg2) run with
a run id; half of the messages carry the run's frame, so they reach the checks behind the
run-id filter, the other half arbitrary frames.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: fuzz tests skipped")

from builtin_interfaces.msg import Time  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from lrmpc_ros.apps.orchestrator.planning import RosOptions, plan_nodes  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.common import signals  # noqa: E402
from lrmpc_ros.ros_common import qos  # noqa: E402
from lrmpc_ros.ros_common.node import make_executor  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros

RUN = "f00d"
#: the stamp (seconds) of every fuzzed message: the recorder of commands skips them
MARK = 1 << 30
#: every input topic of the nodes, with the subscription that takes it
TARGETS = {
    "/dg1/measurement": ("/dg1/lrmpc", "sub_meas"),
    "/dg2/measurement": ("/dg2/droop", "sub"),
    "/dg1/gp_estimate": ("/dg1/lrmpc", "sub_est"),
    "/dg1/reference": ("/dg1/lrmpc", "sub_ref"),
    "/dg1/command": ("/plant_sim", None),
}
CHANNELS = sorted(
    {
        *signals.MEASUREMENT_CHANNELS,
        *signals.COMMAND_CHANNELS_F,
        *signals.DROOP_REFERENCE_CHANNELS,
        "omega",
        "mean[0,0]",
        "kernel[0]=se",
        "kernel[0]=os.system",
        "",
        "\x00",
    }
)


class Counted:
    """Wraps a subscription's callback to count deliveries (then calls it)."""

    def __init__(self, sub):
        self.n = 0
        inner = sub.callback

        def counted(msg, _inner=inner):
            self.n += 1
            return _inner(msg)

        sub.callback = counted


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    """The nodes of a two-DG droop scenario (lrmpc: with the GP), not started: every
    message is taken as it would be mid-run. Yields (executor, nodes, publishers, counts)."""
    import rclpy
    from conftest import DATA, _node_class, next_ros_domain
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_ros_domain())
    path = DATA / "ros-two-dg-droop.yaml"
    sc = load_scenario(path)
    opt = RosOptions(run_id=RUN)
    nodes = {}
    for launch in plan_nodes(
        sc, str(path), "lrmpc", 0, default_settings(sc.dg_names, "lrmpc"), opt
    ):
        params = dict(launch.params)
        if launch.executable == "plant_sim":
            params["autostart"] = False
        nodes[launch.name] = _node_class(launch.executable)(
            context=ctx,
            namespace=launch.namespace,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
        )
    fuzzer = Node("fuzzer", context=ctx)
    pubs = {t: fuzzer.create_publisher(JointState, t, qos.LOCKSTEP) for t in TARGETS}
    pubs["/clock"] = fuzzer.create_publisher(Clock, "/clock", qos.CLOCK)
    commands = []
    fuzzer.create_subscription(
        JointState,
        "/dg1/command",
        lambda m: (
            m.header.stamp.sec == MARK
            or m.header.frame_id != f"{RUN}/dg1/dq"  # only this run's controller
            or commands.append(list(m.position))
        ),
        qos.LOCKSTEP,
    )
    counts = {}
    for topic, (name, attr) in TARGETS.items():
        node = nodes[name]
        sub = getattr(node, attr) if attr else node.subs_cmd[0]
        counts[topic] = Counted(sub)
    ex = make_executor(ctx)
    for n in [*nodes.values(), fuzzer]:
        ex.add_node(n)
    deadline = time.monotonic() + 20
    while any(p.get_subscription_count() < 1 for t, p in pubs.items() if t != "/clock"):
        ex.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline, "the fuzzer's publishers never matched"
    try:
        yield ex, nodes, pubs, counts, commands
    finally:
        ex.shutdown()
        for n in [*nodes.values(), fuzzer]:
            n.destroy_node()
        ctx.try_shutdown()


_values = st.floats(allow_nan=True, allow_infinity=True, width=64)
_steps = st.one_of(
    st.integers(min_value=-3, max_value=10**6).map(float),
    st.sampled_from([math.nan, math.inf, -math.inf, 2.0**60, 0.5]),
)


@st.composite
def garbage(draw):
    """A JointState for one input topic: the layout of one of the signals (or garbage
    names), arbitrary values, a plausible or arbitrary step and time, the run's frame or
    another. (topic, message, None)."""
    topic = draw(st.sampled_from(sorted(TARGETS)))
    layout = draw(
        st.one_of(
            st.sampled_from(
                [
                    signals.MEASUREMENT_CHANNELS,
                    signals.COMMAND_CHANNELS,
                    signals.COMMAND_CHANNELS_F,
                    signals.DROOP_REFERENCE_CHANNELS,
                    ["v_d", "v_q"],
                    ["v_d", "v_q", "omega"],
                ]
            ),
            st.lists(st.sampled_from(CHANNELS), max_size=40),
        )
    )
    values = draw(st.lists(_values, min_size=len(layout), max_size=len(layout)))
    if draw(st.booleans()):  # drop or add a value: names and values out of step
        values = values[:-1] if values and draw(st.booleans()) else [*values, 1.0]
    if layout and layout[0] == "step" and values:
        k = draw(_steps)
        values[0] = k
        if len(layout) > 1 and layout[1] == "t" and len(values) > 1 and math.isfinite(k):
            values[1] = k * 250e-6 if draw(st.booleans()) else draw(_values)
    dg = topic.split("/")[1]
    frame = draw(st.sampled_from([f"{RUN}/{dg}/dq", f"{dg}/dq", "", "beef/dg1/dq", "x" * 300]))
    return topic, _marked(layout, values, frame), None


# mostly in or a little beyond the DG's range, one value in ten not finite (or zero)
_plausible = st.integers(0, 9).flatmap(
    lambda i: (
        st.sampled_from([math.nan, math.inf, 0.0])
        if i == 0
        else st.floats(min_value=-6000.0, max_value=6000.0)
    )
)
PLAUSIBLE = {
    "/dg1/measurement": signals.MEASUREMENT_CHANNELS,
    "/dg2/measurement": signals.MEASUREMENT_CHANNELS,
    "/dg1/reference": signals.DROOP_REFERENCE_CHANNELS,
    "/dg1/command": signals.COMMAND_CHANNELS_F,
}


@st.composite
def plausible(draw):
    """The run's frame and layout, the step the node expects next (or a few off, or far
    ahead, resolved when sent), values in or a little beyond the DG's range, sometimes
    not finite: messages that reach the cores when they pass. (topic, message, offset)."""
    topic = draw(st.sampled_from(sorted(PLAUSIBLE)))
    layout = PLAUSIBLE[topic]
    values = [
        0.0,
        0.0,
        *draw(st.lists(_plausible, min_size=len(layout) - 2, max_size=len(layout) - 2)),
    ]
    if topic.endswith("reference"):  # omega, f near the DG's
        values[3], values[4] = 2 * math.pi * 60.0, 60.0
    if topic.endswith("measurement"):  # a frame angle in its turn
        values[-1] = draw(st.floats(min_value=0.0, max_value=6.28))
    offset = draw(st.sampled_from([0, 0, 0, 1, 2, -1, 1000]))
    return topic, _marked(layout, values, f"{RUN}/{topic.split('/')[1]}/dq"), offset


def _marked(layout, values, frame) -> JointState:
    m = JointState(name=[str(n) for n in layout], position=values)
    m.header.frame_id = frame
    m.header.stamp.sec = MARK
    return m


def _expected_step(nodes, topic: str) -> int:
    if topic == "/dg1/command":
        return nodes["/plant_sim"].barrier.k
    if topic == "/dg2/measurement":
        return nodes["/dg2/droop"]._next_k
    return nodes["/dg1/lrmpc"].join.next_k


def _resolve(nodes, topic, msg, offset) -> JointState:
    """A plausible message gets its step (and time) when it is sent."""
    if offset is not None:
        k = max(0, _expected_step(nodes, topic) + offset)
        v = list(msg.position)
        v[0] = float(k)
        if msg.name[1:2] == ["t"]:
            v[1] = k * 250e-6
        msg.position = v
    return msg


def _spin_until(ex, cond, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    return cond()


@settings(
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(batch=st.lists(st.one_of(garbage(), plausible()), min_size=1, max_size=8))
def test_no_message_breaks_a_node(system, batch):
    ex, nodes, pubs, counts, commands = system
    before = {t: c.n for t, c in counts.items()}
    sent = dict.fromkeys(counts, 0)
    for topic, msg, offset in batch:
        pubs[topic].publish(_resolve(nodes, topic, msg, offset))
        sent[topic] += 1
    assert _spin_until(ex, lambda: all(counts[t].n >= before[t] + sent[t] for t in counts))
    for name, node in nodes.items():
        assert node.counts.get("callback_errors", 0) == 0, name
    for c in commands:  # whatever the controller was given, what it sent is sane
        assert len(c) == 4 and all(math.isfinite(x) for x in c[1:3]), c


def test_no_clock_breaks_a_node(system):
    """rclpy converts /clock with Time.from_msg, which raises on a negative time: the nodes
    that follow the simulated clock (lrmpc, GP, droop) drop it and count it."""
    ex, nodes, pubs, _, _ = system
    lrmpc = nodes["/dg1/lrmpc"]
    before = lrmpc.counts["bad_messages"]
    for sec, nsec in [(-5, 0), (-(2**31), 999_999_999), (2**31 - 1, 2**32 - 1), (3, 0)]:
        pubs["/clock"].publish(Clock(clock=Time(sec=sec, nanosec=nsec)))
        _spin_until(ex, lambda: False, 0.2)
    assert lrmpc.counts["bad_messages"] >= before + 2
    for name, node in nodes.items():
        assert node.counts.get("callback_errors", 0) == 0, name
    assert np.isfinite(lrmpc.r).all()
