"""Every project node publishes its health on /diagnostics; rejected parameters show there."""

from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.ros


def test_nodes_report_health_and_rejected_parameters(ros_context, data_dir):
    from conftest import _node_class
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from lrmpc_ros.apps.orchestrator.planning import RosOptions, plan_nodes
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from lrmpc_ros.ros_common import qos
    from lrmpc_ros.ros_common.node import make_executor
    from plant_sim_node.scenario import load_scenario

    path = data_dir / "ros-short.yaml"
    sc = load_scenario(path)
    nodes = {}
    ex = make_executor(ros_context)
    seen: dict[str, DiagnosticStatus] = {}
    try:
        for launch in plan_nodes(
            sc, str(path), "lrmpc", 0, default_settings(sc.dg_names, "lrmpc"), RosOptions()
        ):
            params = (
                dict(launch.params, autostart=False)
                if launch.executable == "plant_sim"
                else launch.params
            )
            cls = _node_class(launch.executable)
            nodes[launch.name] = cls(
                context=ros_context,
                namespace=launch.namespace,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
            )
        listener = Node("listener", context=ros_context)
        listener.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: seen.update({s.name: s for s in m.status if s.name.endswith(": health")}),
            qos.DIAGNOSTICS,
        )
        for n in [*nodes.values(), listener]:
            ex.add_node(n)
        lrmpc = next(n for name, n in nodes.items() if name.endswith("/lrmpc"))
        result = lrmpc.set_parameters([Parameter("pi.f_current_hz", value=1000.0)])[0]
        assert not result.successful and "read-only" in result.reason
        t0 = time.monotonic()
        while time.monotonic() - t0 < 3.0 and len(seen) < 3:
            ex.spin_once(timeout_sec=0.05)
        t1 = time.monotonic()
        while time.monotonic() - t1 < 1.2:  # one more period for the rejection to show
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        for n in nodes.values():
            n.destroy_node()
    names = set(seen)
    assert {"/plant_sim: health", "/dg1/gp_estimator: health", "/dg1/lrmpc: health"} <= names, names
    st = seen["/dg1/lrmpc: health"]
    text = st.message + " ".join(f"{kv.key}={kv.value}" for kv in st.values)
    assert st.level != DiagnosticStatus.OK and "reject" in text, (st.level, text)


def test_attach_reports_readiness_health_and_parameter_checks(ros_context):
    """The one set-up call of every node: readiness waits for a publisher on each required
    subscription, then asks the node's own condition; a refused change is in the health."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from lrmpc_ros.ros_common import qos
    from lrmpc_ros.ros_common.node import attach_reports
    from lrmpc_ros.ros_common.params import ParamSpec, declare

    applied = []
    node = Node("reports_probe", namespace="/dg7", context=ros_context)
    src = Node("reports_source", context=ros_context)
    try:
        specs = [ParamSpec("gain", 1.0, "a gain", lo=0.0, hi=10.0)]
        declare(node, specs)
        sub = node.create_subscription(JointState, "measurement", lambda m: None, qos.LOCKSTEP)
        other = node.create_subscription(JointState, "extra", lambda m: None, qos.LOCKSTEP)
        reports = attach_reports(
            node,
            "dg7",
            specs,
            inputs={"measurement": sub, "extra": other},
            required=[sub],  # "extra" is timed in the health report, not waited for
            counters=lambda: {"steps": 3},
            apply=lambda name, value: applied.append((name, value)),
            extra_ready=lambda: (False, "not started"),
        )
        assert reports.readiness.status() == (False, "waiting for publishers on /dg7/measurement")
        src.create_publisher(JointState, "/dg7/measurement", qos.LOCKSTEP)
        deadline = time.monotonic() + 10.0
        while reports.readiness.status()[1].startswith("waiting"):
            assert time.monotonic() < deadline, "the publisher never matched"
            time.sleep(0.02)
        assert reports.readiness.status() == (False, "not started")
        ok = node.set_parameters([Parameter("gain", value=2.5)])[0]
        bad = node.set_parameters([Parameter("gain", value=-1.0)])[0]
        assert ok.successful and not bad.successful and applied == [("gain", 2.5)]
        rep = reports.health.publish()
        assert "parameter rejected" in rep.message and rep.values["steps"] == "3"
        assert {"age.measurement", "age.extra"} <= set(rep.values)
    finally:
        node.destroy_node()
        src.destroy_node()
