"""The fault matrix of docs/faults.md against the nodes spun in-process (conftest
``ros_spin``): one test per row. An injector node on the run's domain sends the faulty
message(s) while the run goes on, once for every measurement the plant publishes (or as a
flood); the run must end with a record equal to the unfaulted in-process run bit for bit
(so THD, violations and every command are those of the run without the fault), the right
node must have counted the fault, and no callback may have failed.

The injector writes with the run's own frame (``<run_id>/dg1/dq``) unless the row is
about another run's messages: so the checks behind the run-id filter are the ones tested.
(A message with the run's frame and plausible content, e.g. a command for the next step,
cannot be told from the run's own: the run id guards against mistakes and cross-talk,
not against a sender that copies it; docs/faults.md.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: fault tests skipped")

from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_ros_nodes import assert_records_equal  # noqa: E402

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.common import signals, topics  # noqa: E402
from lrmpc_ros.nodes.estimate_codec import EstimateEncoder  # noqa: E402
from lrmpc_ros.ros_common import qos, wire  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

T_S = 250e-6
CONTROLLER = "pi"  # the GP node runs as well (single-DG scenario); pi is the fastest loop


@pytest.fixture(scope="module")
def reference():
    """The unfaulted run (in-process: ROS mode equals it bit for bit, tested elsewhere)."""
    from conftest import DATA

    path = DATA / "ros-short.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, CONTROLLER)
    rec, _ = run_inprocess(sc, CONTROLLER, 0, settings, progress=False)
    return path, settings, rec


class Injector(Node):
    """Answers every measurement of the run with ``make(k)`` -> [(topic, msg), ...]."""

    def __init__(self, ctx, make, flood: int = 1):
        super().__init__("fault_injector", context=ctx)
        self.make = make
        self.flood = flood
        self.pubs: dict[str, object] = {}
        self.sent = 0
        self.create_subscription(JointState, "/dg1/measurement", self._on_measurement, qos.LOCKSTEP)

    def _pub(self, topic: str, msg):
        if topic not in self.pubs:
            kind = {topics.DONE: qos.LATCHED, topics.START: qos.LATCHED, topics.CLOCK: qos.CLOCK}
            q = kind.get(topic, qos.LOCKSTEP)
            self.pubs[topic] = self.create_publisher(type(msg), topic, q)
        return self.pubs[topic]

    def _on_measurement(self, msg):
        if msg.header.stamp.sec == MARK:  # its own, looped back
            return
        k = int(msg.position[0])
        for _ in range(self.flood):
            for topic, fault in self.make(k, msg):
                self._pub(topic, fault).publish(fault)
                self.sent += 1


#: the stamp (seconds) of every injected JointState: how the injector knows its own
MARK = 1 << 30


def joint(frame: str, names, values) -> JointState:
    m = JointState()
    m.header.frame_id = frame
    m.header.stamp.sec = MARK
    m.name = list(names)
    m.position = [float(v) for v in values]
    return m


def measurement_like(msg, **change) -> JointState:
    v = list(msg.position)
    for name, value in change.items():
        v[signals.MEASUREMENT_CHANNELS.index(name)] = value
    return joint(msg.header.frame_id, msg.name, v)


def _estimate(run_id: str, step: int, **change) -> JointState:
    """A well-formed GP estimate for ``step`` (a real prediction), then ``change``d."""
    from lrmpc_ros.control.factory import make_estimator

    est = make_estimator({"refit_interval": 0})
    try:
        pred = est.make_step(0, np.array([100.0, 0.0]))
    finally:
        est.close()
    names, values = EstimateEncoder().encode(step, pred)
    values = values.copy()
    for name, value in change.items():
        values[names.index(name)] = value
    return joint(f"{run_id}/dg1/dq", names, values)


def _done(run_id: str, steps: str) -> DiagnosticStatus:
    values = {"run_id": run_id, "steps": steps, "mode": "lockstep"}
    return DiagnosticStatus(
        name="/plant_sim", values=[KeyValue(key=k, value=v) for k, v in values.items()]
    )


def fault(row: str, run_id: str):
    """``make(k, measurement k) -> [(topic, message), ...]``: what the injector sends, for
    one row of the matrix, each time the plant publishes a measurement."""
    frame = f"{run_id}/dg1/dq"
    meas, cmd, est = "/dg1/measurement", "/dg1/command", "/dg1/gp_estimate"
    command = signals.COMMAND_CHANNELS

    def cmd_msg(values, frame=frame):
        return [(cmd, joint(frame, command, values))]

    renamed = [*signals.MEASUREMENT_CHANNELS[:4], "i_fx", *signals.MEASUREMENT_CHANNELS[5:]]
    previous = {}

    def flood_of_past_steps(k, m):  # the previous step's measurement again
        out = [(meas, previous["m"])] if "m" in previous else []
        previous["m"] = measurement_like(m)
        return out

    rows = {
        "measurement NaN": lambda k, m: [(meas, measurement_like(m, v_d=math.nan))],
        "measurement Inf": lambda k, m: [(meas, measurement_like(m, i_oq=math.inf))],
        "measurement step Inf": lambda k, m: [(meas, measurement_like(m, step=math.inf))],
        "measurement t 1e20": lambda k, m: [(meas, measurement_like(m, t=1e20))],
        "measurement channel renamed": lambda k, m: [(meas, joint(frame, renamed, m.position))],
        "measurement step k+1000": lambda k, m: [
            (meas, measurement_like(m, step=k + 1000, t=(k + 1000) * T_S))
        ],
        "measurement of another run": lambda k, m: [
            (meas, joint("feedbeef/dg1/dq", m.name, m.position))
        ],
        "measurement flood of past steps": flood_of_past_steps,
        "estimate NaN": lambda k, m: [(est, estimate(frame, k + 1, {"mean[0,0]": math.nan}))],
        "estimate Inf": lambda k, m: [(est, estimate(frame, k + 1, {"radius[1,1]": math.inf}))],
        "estimate unknown class": lambda k, m: [
            (est, estimate(frame, k + 1, kernel="kernel[0]=os.system"))
        ],
        "command u NaN": lambda k, m: cmd_msg([k, math.nan, 0.0]),
        "command step Inf": lambda k, m: cmd_msg([math.inf, 0.0, 0.0]),
        "command 1e6 V from an outsider": lambda k, m: cmd_msg([k, 1e6, 0.0], frame=""),
        "command 1e6 V with the run's frame": lambda k, m: cmd_msg([k, 1e6, 0.0]),
        "command for a step far ahead": lambda k, m: cmd_msg([k + 1000, 100.0, 0.0]),
        "reference v_d 1e6": lambda k, m: [
            ("/dg1/reference", joint(frame, ["v_d", "v_q"], [1e6, 0.0]))
        ],
        "plant done with 0 steps": lambda k, m: [(topics.DONE, _done(run_id, "0"))],
        "plant done of another run": lambda k, m: [(topics.DONE, _done("feedbeef", "200"))],
        "clock negative": lambda k, m: [(topics.CLOCK, Clock(clock=Time(sec=-5)))],
    }
    return rows[row]


_PREDICTION = {}


def estimate(frame: str, step: int, change=None, kernel: str | None = None) -> JointState:
    """A well-formed GP estimate for ``step`` (a real prediction), ``change``d, or with its
    first kernel channel renamed to ``kernel``."""
    if not _PREDICTION:
        from lrmpc_ros.control.factory import make_estimator

        est = make_estimator({"refit_interval": 0})
        try:
            _PREDICTION["p"] = est.make_step(0, np.array([100.0, 0.0]))
        finally:
            est.close()
    names, values = EstimateEncoder().encode(step, _PREDICTION["p"])
    names, values = list(names), values.copy()
    for name, value in (change or {}).items():
        values[names.index(name)] = value
    if kernel is not None:
        names[next(i for i, n in enumerate(names) if n.startswith("kernel[0]="))] = kernel
    return joint(frame, names, values)


LRMPC, GP, PLANT = "/dg1/lrmpc", "/dg1/gp_estimator", "/plant_sim"
# (row, copies per measurement, {node: {counter: at least}}); the run has 200 steps
ROWS = [
    ("measurement NaN", 1, {LRMPC: {"bad_messages": 150}, GP: {"bad_messages": 150}}),
    ("measurement Inf", 1, {LRMPC: {"bad_messages": 150}, GP: {"bad_messages": 150}}),
    ("measurement step Inf", 1, {GP: {"bad_messages": 150}}),
    ("measurement t 1e20", 1, {GP: {"bad_messages": 150}}),
    ("measurement channel renamed", 1, {LRMPC: {"bad_messages": 150}}),
    ("measurement step k+1000", 1, {LRMPC: {"future_steps": 150}, GP: {"future_steps": 150}}),
    ("measurement of another run", 1, {LRMPC: {"foreign_messages": 150}}),
    ("measurement flood of past steps", 20, {LRMPC: {"stale_measurements": 2000}}),
    ("estimate NaN", 1, {LRMPC: {"bad_messages": 150}}),
    ("estimate Inf", 1, {LRMPC: {"bad_messages": 150}}),
    ("estimate unknown class", 1, {LRMPC: {"bad_messages": 150}}),
    ("command u NaN", 1, {PLANT: {"bad_messages": 150}}),
    ("command step Inf", 1, {PLANT: {"bad_messages": 150}}),
    ("command 1e6 V from an outsider", 1, {PLANT: {"foreign_messages": 150}}),
    ("command 1e6 V with the run's frame", 1, {PLANT: {"bad_messages": 150}}),
    ("command for a step far ahead", 1, {PLANT: {"future_commands.dg1": 150}}),
    ("reference v_d 1e6", 1, {LRMPC: {"bad_messages": 150}}),
    ("plant done with 0 steps", 1, {"collection": {"bad": 1}}),
    ("plant done of another run", 1, {"collection": {"foreign": 1}}),
    ("clock negative", 1, {LRMPC: {"bad_messages": 1}, GP: {"bad_messages": 1}}),
]


def counters(node) -> dict:
    """Everything a node reports as counters on /diagnostics."""
    report = getattr(node, "_counters", None)
    return dict(report()) if report is not None else dict(node.counts)


@pytest.mark.parametrize("row, copies, expected", ROWS, ids=[r[0] for r in ROWS])
def test_fault_matrix_row(ros_spin, reference, row, copies, expected):
    path, settings, ref = reference
    injectors = []

    def extra(ctx, run_id):
        injectors.append(Injector(ctx, fault(row, run_id), copies))
        return injectors

    run = ros_spin(path, CONTROLLER, settings=settings, extra_nodes=extra, timeout_s=60)
    assert injectors[0].sent >= 150  # the faults went out during the run
    assert_records_equal(run.record, ref)  # as if they had never come
    assert run.record.dgs["dg1"]["missed"].sum() == 0
    for node, least in expected.items():
        got = (
            {"bad": run.collector.bad, "foreign": run.collector.foreign}
            if node == "collection"
            else counters(run.nodes[node])
        )
        for counter, n in least.items():
            assert got.get(counter, 0) >= n, (node, counter, got)
    for name, node in run.nodes.items():
        assert node.counts.get("callback_errors", 0) == 0, name


def test_an_outsiders_start_does_not_start_the_plant(ros_context):
    """/plant/start carries the run id: a start of another run (or an empty one) leaves
    the plant waiting; its own run's starts it."""
    import time

    from conftest import _node_class
    from rclpy.parameter import Parameter

    from lrmpc_ros.ros_common.node import make_executor

    plant = _node_class("plant_sim")(
        context=ros_context,
        parameter_overrides=[
            Parameter("scenario", value="single-dg-harmonic"),
            Parameter("autostart", value=False),
            Parameter("run_id", value="ab12"),
        ],
    )
    src = Node("starter", context=ros_context)
    pub = src.create_publisher(String, topics.START, qos.LATCHED)
    ex = make_executor(ros_context)
    ex.add_node(plant)
    ex.add_node(src)
    try:
        for data in ("", "feedbeef"):
            pub.publish(String(data=data))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
        assert not plant.started and plant.counts["foreign_messages"] >= 2
        pub.publish(String(data="ab12"))
        end = time.monotonic() + 10.0
        while not plant.started and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert plant.started
    finally:
        ex.shutdown()
        plant.destroy_node()
        src.destroy_node()


def _set_remotely(ex, client, params):
    """SetParameters through the node's service, as any participant on the domain can."""
    import time

    assert client.wait_for_services(timeout_sec=10.0)
    future = client.set_parameters(params)
    end = time.monotonic() + 10.0
    while not future.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    return future.result().results


def test_outsiders_parameter_changes_that_would_break_the_loop_are_refused(ros_context):
    """The matrix' SetParameters rows, through the parameter services: a reference outside
    the constraint set X (|v| <= 1.5 v_peak = 734.8 V), timeouts below their run-time
    bounds (estimate 0.1 s, plant 0.5 s), and what must not change mid-run (wait_for_estimate,
    use_sim_time) are refused; changes within the bounds are applied."""
    from conftest import _node_class
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from lrmpc_ros.ros_common.node import make_executor

    lrmpc = _node_class("lrmpc")(
        context=ros_context,
        namespace="/dg1",
        parameter_overrides=[Parameter("controller", value="pi"), Parameter("run_id", value="ab")],
    )
    plant = _node_class("plant_sim")(
        context=ros_context,
        parameter_overrides=[
            Parameter("scenario", value=str(_ros_short())),
            Parameter("autostart", value=False),
        ],
    )
    outsider = Node("outsider", context=ros_context)
    ex = make_executor(ros_context)
    for n in (lrmpc, plant, outsider):
        ex.add_node(n)
    try:
        to_lrmpc = AsyncParameterClient(outsider, "/dg1/lrmpc")
        to_plant = AsyncParameterClient(outsider, "/plant_sim")
        refused = [
            (to_lrmpc, Parameter("reference.v_d", value=5000.0)),
            (to_lrmpc, Parameter("reference.v_q", value=-1000.0)),  # X: 1.85 pu = 906 V
            (to_lrmpc, Parameter("estimate_timeout_s", value=0.0)),
            (to_lrmpc, Parameter("wait_for_estimate", value=False)),
            (to_lrmpc, Parameter("use_sim_time", value=False)),
            (to_plant, Parameter("timeout_s", value=0.001)),
        ]
        for client, p in refused:
            (result,) = _set_remotely(ex, client, [p])
            assert not result.successful, p.name
        assert lrmpc.r.tolist() == [pytest.approx(489.898, abs=1e-3), 0.0]
        assert lrmpc.join.timeout_s == 1.0 and lrmpc.join.wait_for_estimate
        assert plant.barrier.timeout_s == 5.0
        for client, p in [
            (to_lrmpc, Parameter("reference.v_d", value=700.0)),
            (to_lrmpc, Parameter("estimate_timeout_s", value=0.1)),
            (to_plant, Parameter("timeout_s", value=0.5)),
        ]:
            (result,) = _set_remotely(ex, client, [p])
            assert result.successful, (p.name, result.reason)
        assert lrmpc.r[0] == 700.0 and lrmpc.join.timeout_s == 0.1
        assert plant.barrier.timeout_s == 0.5
    finally:
        ex.shutdown()
        for n in (lrmpc, plant, outsider):
            n.destroy_node()


def _ros_short():
    from conftest import DATA

    return DATA / "ros-short.yaml"


def test_w_outside_and_invalid_outputs_are_counted_and_shown(ros_context):
    """The controller core reports per step ControllerOutput.extra["w_inside"] (1.0, 0.0,
    NaN; absent: not reported): the node counts the steps with 0.0 in ``w_outside``, which
    /diagnostics shows as a WARN; a command that is not finite (or beyond the DG's bound)
    is never sent and counted in ``invalid_outputs``."""
    from conftest import _node_class
    from rclpy.parameter import Parameter

    from lrmpc_ros.common.signals import Measurement
    from lrmpc_ros.control.base import ControllerOutput
    from lrmpc_ros.nodes.step_join import ReadyStep
    from lrmpc_ros.ros_common.diagnostics import WARN

    node = _node_class("lrmpc")(
        context=ros_context,
        namespace="/dg1",
        parameter_overrides=[Parameter("controller", value="pi")],
    )
    outputs = iter(
        [
            ControllerOutput(np.array([400.0, 0.0]), extra={"w_inside": 1.0}),
            ControllerOutput(np.array([400.0, 0.0]), extra={"w_inside": 0.0}),
            ControllerOutput(np.array([400.0, 0.0]), extra={"w_inside": math.nan}),
            ControllerOutput(np.array([400.0, 0.0])),
            ControllerOutput(np.array([400.0, 0.0]), extra={"w_inside": 0.0}),
            ControllerOutput(np.array([math.nan, 0.0])),
            ControllerOutput(np.array([1e7, 0.0])),
        ]
    )
    node.controller = type(
        "Stub", (), {"command": lambda self, inp: next(outputs), "finish_step": lambda self: None}
    )()
    sent = []
    reader = wire.JointStateReader()
    node.pub_cmd.publish = lambda data: sent.append(list(reader.read(data).values))
    z = np.zeros(2)
    try:
        for k in range(7):
            m = Measurement(k, k * T_S, np.array([489.0, 0.0]), z, z, 0.0)
            node._compute_step(ReadyStep(m, None, None, False, 0.0))
        assert node.counts["w_outside"] == 2 and node.counts["invalid_outputs"] == 2
        assert [c[0] for c in sent] == [0.0, 1.0, 2.0, 3.0, 4.0]  # steps 5 and 6 not sent
        report = node.reports.health.evaluate()
        assert report.level == WARN and "disturbance outside W-hat" in report.message
        assert "invalid output" in report.message
    finally:
        node.destroy_node()
