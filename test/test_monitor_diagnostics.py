"""/diagnostics health helper: the ROS-free evaluation, and one live node with it attached."""

from __future__ import annotations

import time

import pytest

from lrmpc_ros.ros_common.diagnostics import (
    ERROR,
    OK,
    WARN,
    CounterTracker,
    EventState,
    InputState,
    evaluate_health,
)


def test_fresh_inputs_are_ok_and_report_ages():
    rep = evaluate_health(
        10.0,
        {"measurement": InputState(9.9, 40, stale_after_s=1.0)},
        values={"step_time_us": 45.25, "controller": "lrmpc"},
    )
    assert rep.level == OK and rep.message == "ok"
    assert rep.values["age.measurement"] == "0.100"
    assert rep.values["count.measurement"] == "40"
    assert rep.values["step_time_us"] == "45.25" and rep.values["controller"] == "lrmpc"


def test_stale_input_warns_and_names_it():
    rep = evaluate_health(
        10.0,
        {
            "measurement": InputState(7.5, 3, stale_after_s=1.0),
            "gp_estimate": InputState(9.95, 3, stale_after_s=1.0),
        },
    )
    assert rep.level == WARN
    assert rep.message == "stale input: measurement (2.5 s)"
    assert [r.key for r in rep.reasons] == ["measurement"]


def test_very_stale_input_is_an_error_when_asked():
    rep = evaluate_health(100.0, {"command": InputState(50.0, 1, 1.0, error_after_s=10.0)})
    assert rep.level == ERROR and "stale input: command" in rep.message


def test_never_seen_input_is_waiting_not_stale():
    rep = evaluate_health(100.0, {"measurement": InputState(None)})
    assert rep.level == OK and rep.message == "waiting for measurement"
    assert rep.values["age.measurement"] == "never"


def test_inactive_node_is_not_stale():
    rep = evaluate_health(100.0, {"measurement": InputState(1.0)}, active=False)
    assert rep.level == OK and rep.message == "idle"


@pytest.mark.parametrize(
    "counter, level, reason",
    [
        ("fallbacks", WARN, "fallback used"),
        ("estimate_timeouts", WARN, "deadline missed"),
        ("deadline_missed", WARN, "deadline missed"),
        ("missed.dg1", WARN, "deadline missed"),
        ("late_commands.dg2", WARN, "late input"),
        ("duplicate_commands.dg2", WARN, "duplicate input"),
        ("solver_failures", ERROR, "solver failure"),
        ("parameter_rejected", WARN, "parameter rejected"),
        ("bad_messages", WARN, "bad message"),
    ],
)
def test_recent_events_raise_the_level(counter, level, reason):
    rep = evaluate_health(10.0, events={counter: EventState(3, 8.0, recent=2)}, hold_s=5.0)
    assert rep.level == level
    assert rep.message.startswith(reason)
    assert "+2 in 5 s, 3 in total" in rep.message
    # an old event no longer counts, the counter is still reported
    old = evaluate_health(20.0, events={counter: EventState(3, 8.0)}, hold_s=5.0)
    assert old.level == OK and old.values[counter] == "3"


def test_event_detail_and_explicit_error_order():
    rep = evaluate_health(
        10.0,
        {"measurement": InputState(5.0, 1, 1.0)},
        {"parameter_rejected": EventState(1, 9.5, "reference.v_d: must be <= 5000", 1)},
        error="QP solver crashed",
    )
    assert rep.level == ERROR
    assert rep.message.startswith("QP solver crashed; ")
    assert "parameter rejected: reference.v_d: must be <= 5000" in rep.message
    assert "stale input: measurement (5.0 s)" in rep.message


def test_unknown_counters_are_values_only():
    rep = evaluate_health(1.0, events={"steps": EventState(100, 0.9, recent=10)})
    assert rep.level == OK and rep.values["steps"] == "100"


def test_counter_tracker_sees_increases_within_the_hold_window():
    tr = CounterTracker(hold_s=5.0)
    ev = tr.update(0.0, {"fallbacks": 0, "steps": 10})
    assert ev["fallbacks"].last_s is None and ev["fallbacks"].recent == 0
    ev = tr.update(1.0, {"fallbacks": 2, "steps": 20})
    assert ev["fallbacks"].last_s == 1.0 and ev["fallbacks"].recent == 2
    ev = tr.update(3.0, {"fallbacks": 5})
    assert ev["fallbacks"].recent == 5
    ev = tr.update(7.0, {"fallbacks": 5})  # window (2, 7]: +3 since the sample at 1.0
    assert ev["fallbacks"].recent == 3 and ev["fallbacks"].last_s == 3.0
    ev = tr.update(20.0, {"fallbacks": 5})
    assert ev["fallbacks"].recent == 0
    rep = evaluate_health(20.0, events=ev)
    assert rep.level == OK
    ev = tr.update(21.0, {"fallbacks": 0})  # a restarted node: not an event
    assert ev["fallbacks"].count == 0 and ev["fallbacks"].last_s == 3.0


def test_counter_tracker_first_look_with_events_counts():
    ev = CounterTracker().update(5.0, {"fallbacks": 4, "note": "text"})
    assert ev["fallbacks"].last_s == 5.0 and "note" not in ev


# ------------------------------------------------------------------------------------
# live: a node with the helper attached goes to WARN when its input stops
# ------------------------------------------------------------------------------------
@pytest.mark.ros
def test_live_node_goes_warn_when_input_goes_stale(ros_domain):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.ros_common import qos
    from lrmpc_ros.ros_common.diagnostics import attach_health

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        dut = Node("lrmpc", namespace="/dg1", context=ctx)
        got = []
        sub = dut.create_subscription(
            JointState, "/dg1/measurement", lambda m: got.append(m), qos.LOCKSTEP
        )
        counts = {"fallbacks": 0}
        health = attach_health(
            dut,
            "dg1",
            inputs={"measurement": sub},
            counters=lambda: counts,
            values=lambda: {"kind": "lrmpc"},
            period_s=0.2,
            stale_after_s=0.4,
            hold_s=0.5,
        )
        src = Node("plant", context=ctx)
        pub = src.create_publisher(JointState, "/dg1/measurement", qos.LOCKSTEP)
        listener = Node("listener", context=ctx)
        seen = []
        listener.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: seen.extend((time.monotonic(), s) for s in m.status),
            qos.DIAGNOSTICS,
        )
        ex = SingleThreadedExecutor(context=ctx)
        for n in (dut, src, listener):
            ex.add_node(n)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:  # input flowing: OK
            pub.publish(JointState())
            ex.spin_once(timeout_sec=0.01)
        t_stop = time.monotonic()
        counts["fallbacks"] = 1
        while time.monotonic() - t_stop < 1.2:  # no input: stale after 0.4 s
            ex.spin_once(timeout_sec=0.02)
        ex.shutdown()
    finally:
        ctx.try_shutdown()
    assert got, "the wrapped subscription still delivers to the node's callback"
    mine = [(t, s) for t, s in seen if s.name == "/dg1/lrmpc: health"]
    assert mine, f"no health status seen ({[s.name for _, s in seen]})"
    before = [s for t, s in mine if t < t_stop]
    after = [s for t, s in mine if t > t_stop + 0.7]
    assert before and all(s.level == bytes([OK]) for s in before), [
        (s.level, s.message) for s in before
    ]
    assert after and after[-1].level == bytes([WARN])
    assert "stale input: measurement" in after[-1].message
    vals = {kv.key: kv.value for kv in after[-1].values}
    assert vals["kind"] == "lrmpc" and int(vals["count.measurement"]) == len(got)
    assert after[-1].hardware_id == "dg1"
    assert any("fallback used" in s.message for _, s in mine)
    assert health.last_report is not None
