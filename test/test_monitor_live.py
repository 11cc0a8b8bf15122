"""lrmpc-monitor against a live system started here: list, nodes, echo, hz, dashboard.

The system is a small fake of the project's nodes in a subprocess (``python
test_monitor_live.py --fake-system``): /fake_plant publishes /dg1/measurement at 50 Hz of
wall time (stamps 250 us apart: 4 kHz of simulated time), blocks of controller_status and
plant_truth rows (v_abc with a 5 % 5th harmonic), a latched reference and /clock;
/dg1/fake_lrmpc subscribes to the measurement with the /diagnostics health helper
attached; /aux/thermo publishes std_msgs/Float64 (a type the project never uses).
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import next_ros_domain, ros_env, script_command

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve()
RATE_HZ = 50.0
T_S = 250e-6
SUBSTEPS = 10
F0 = 60.0
H5 = 0.05


@pytest.fixture(scope="module")
def system():
    """The fake system's domain (also this process's, while this module's tests run)."""
    domain = next_ros_domain()
    proc = subprocess.Popen(
        [sys.executable, str(HERE), "--fake-system"],
        env=ros_env(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("ready"), line + proc.stdout.read() if proc.poll() else line
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("ROS_DOMAIN_ID", str(domain))
            mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            yield domain
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _monitor_cmd() -> list[str]:
    return script_command("lrmpc-monitor", "lrmpc_ros.apps.monitor.cli")


def _session(domain):
    from lrmpc_ros.apps.monitor import graph as G

    return G.session(domain, "localhost", handle_signals=False)


def _wait_topics(s, names, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s.spin_once(0.05)
        have = {n for n, _ in s.node.get_topic_names_and_types()}
        if set(names) <= have and all(s.node.count_publishers(n) for n in names):
            return
    raise AssertionError(f"topics {names} not seen")


EXPECTED = {
    "/dg1/measurement": "sensor_msgs/msg/JointState",
    "/dg1/controller_status": "sensor_msgs/msg/JointState",
    "/dg1/plant_truth": "sensor_msgs/msg/JointState",
    "/dg1/reference": "sensor_msgs/msg/JointState",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/aux/temperature": "std_msgs/msg/Float64",
}


def test_list_and_nodes_see_every_node(system):
    from lrmpc_ros.apps.monitor import graph as G

    with _session(system) as s:
        _wait_topics(s, list(EXPECTED))
        G.wait_for_graph(s, timeout_s=3.0, min_s=0.5)
        rows = {r.name: r for r in G.topics(s.node)}
        nodes = {n.name: n for n in G.nodes(s.node)}
    for name, typ in EXPECTED.items():
        assert rows[name].types == [typ], (name, rows[name])
    assert rows["/dg1/measurement"].publishers == 1
    assert rows["/dg1/measurement"].subscribers == 1  # fake_lrmpc; ours are not counted
    assert rows["/dg1/measurement"].publisher_nodes == ["/fake_plant"]
    assert rows["/dg1/measurement"].subscriber_nodes == ["/dg1/fake_lrmpc"]
    assert rows["/aux/temperature"].publisher_nodes == ["/aux/thermo"]
    assert {"/fake_plant", "/dg1/fake_lrmpc", "/aux/thermo"} <= set(nodes)
    assert not any(n.startswith("/_") for n in nodes)
    pubs = dict(nodes["/fake_plant"].publishers)
    assert pubs["/dg1/plant_truth"] == ["sensor_msgs/msg/JointState"]
    assert ("/dg1/measurement", ["sensor_msgs/msg/JointState"]) in nodes[
        "/dg1/fake_lrmpc"
    ].subscribers
    text = G.format_topics(list(rows.values()))
    assert any(
        ln.split() == ["/aux/temperature", "std_msgs/msg/Float64", "1", "0"]
        for ln in text.splitlines()
    )


def test_cli_list_json_and_echo_csv(system):
    exe_cmd = _monitor_cmd()
    out = subprocess.run(
        exe_cmd + ["list", "--json", "--domain-id", str(system)],
        env=ros_env(system),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    rows = {r["name"]: r for r in json.loads(out.stdout)}
    assert rows["/dg1/plant_truth"]["types"] == ["sensor_msgs/msg/JointState"]
    out = subprocess.run(
        exe_cmd
        + [
            "echo",
            "/dg1/measurement",
            "--csv",
            "--count",
            "3",
            "--field",
            "step,v_d,i_od",
            "--qos-durability",
            "volatile",
        ],
        env=ros_env(system),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "stamp,step,v_d,i_od"
    rows = [ln.split(",") for ln in lines[1:]]
    assert len(rows) == 3 and all(r[2] == "489.5" and r[3] == "300.0" for r in rows)
    steps = [int(r[1]) for r in rows]
    assert steps == sorted(steps)
    assert float(rows[0][0]) == pytest.approx(steps[0] * T_S, abs=1e-9)


def test_echo_shows_named_fields(system):
    from lrmpc_ros.apps.monitor import echo

    class Args:
        topic = "/dg1/measurement"
        once = True
        count = 0
        csv = False
        field = None
        raw = False
        type = None
        precision = 6
        timeout = 10.0
        qos_durability = "auto"
        qos_depth = 10
        domain_id = system
        discovery = "localhost"

    buf = io.StringIO()
    assert echo.run(Args, out=buf) == 0
    text = buf.getvalue()
    assert text.endswith("---\n")
    lines = text.splitlines()
    assert lines[0].startswith("stamp: ") and lines[0].endswith("  # s")
    assert "frame_id: dg1/dq" in lines
    for expect in (
        "  v_d:   489.5  # V",
        "  v_q:   0.5  # V",
        "  i_od:  300  # A",
        "  i_oq:  20  # A",
    ):
        assert expect in lines, text
    # a latched topic of a type the project never uses, generic view
    Args.topic, Args.field = "/aux/temperature", None
    buf = io.StringIO()
    assert echo.run(Args, out=buf) == 0
    assert buf.getvalue() == "data: 21.5\n---\n"


def test_hz_within_ten_percent(system):
    from lrmpc_ros.apps.monitor import graph as G
    from lrmpc_ros.apps.monitor import hz

    with _session(system) as s:
        _wait_topics(s, ["/dg1/measurement", "/clock"])
        from sensor_msgs.msg import JointState

        # the free-running plant keeps its rate on average: after a stall of the shared
        # machine (the other test worker) it catches up, and a 2 s window can then see up
        # to 60 Hz for 50 (measured); so up to three windows, one of them within 10 %
        for _attempt in range(3):
            rw = hz.measure(s, "/dg1/measurement", JointState, window=1000, duration=2.0)
            wall, sim = rw.stats()
            assert wall is not None and sim is not None, rw.total
            if abs(wall.rate_hz - RATE_HZ) / RATE_HZ < 0.10:
                break
        from rosgraph_msgs.msg import Clock

        rc = hz.measure(s, "/clock", Clock, window=1000, duration=0.8)
        _ = G
    assert abs(wall.rate_hz - RATE_HZ) / RATE_HZ < 0.10, wall
    assert abs(sim.rate_hz - 1 / T_S) / (1 / T_S) < 0.10, sim
    assert sim.std_s < 1e-9 and wall.min_s <= 1 / RATE_HZ <= wall.max_s
    cw, cs = rc.stats()
    assert cs is not None and abs(cs.rate_hz - 1 / T_S) / (1 / T_S) < 0.10


def test_dashboard_renders_live_values(system):
    from lrmpc_ros.apps.monitor import dashboard as D

    with _session(system) as s:
        st = D.DashboardState(f0=F0, thd_cycles=3, domain_id=system)
        live = D.LiveDashboard(s, st)
        end = time.monotonic() + 12.0
        frame = ""
        while time.monotonic() < end:
            live.scan()
            s.spin_for(0.5)
            st.now = time.monotonic()
            frame = D.render(st)
            d = st.dgs.get("dg1")
            if (
                d is not None
                and d.steps
                and d.gp_mean is not None
                and "/dg1/fake_lrmpc: health" in st.nodes
                and D.running_thd(d, F0, 3)[0] is not None
                and d.omega is not None
            ):
                break
    lines = frame.splitlines()
    row = next((ln for ln in lines if ln.startswith("dg1") and "cyc" in ln), None)
    assert row is not None, frame
    cells = row.split()
    assert cells[1:5] == ["489.500", "489.900", "0.500", "0.000"], frame
    assert float(cells[5]) == pytest.approx(100 * H5, abs=1e-3), frame  # THD of the 5th
    gp = lines[lines.index(next(ln for ln in lines if ln.startswith("GP"))) + 1].split()
    assert gp == ["dg1", "300.00", "12.00", "20.00", "8.00"], frame
    ctl = lines[lines.index(next(ln for ln in lines if ln.startswith("CONTROL"))) + 1].split()
    assert ctl[1] == "optimal" and ctl[2] == "45.0", frame
    power = lines[lines.index(next(ln for ln in lines if ln.startswith("POWER"))) + 1].split()
    assert power[3] == "60.000", frame
    assert any("/dg1/fake_lrmpc: health" in ln and ln.split()[0] == "OK" for ln in lines), frame


def test_dashboard_cli_redraws_and_exits_cleanly_on_ctrl_c(system):
    import signal

    proc = subprocess.Popen(
        _monitor_cmd() + ["dashboard", "--rate", "5"],
        env=ros_env(system),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(5.0)  # discovery (up to 3 s), then frames with data
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    from lrmpc_ros.apps.monitor.dashboard import FRAME_SEPARATOR

    frames = [f for f in out.split(FRAME_SEPARATOR + "\n") if f.strip()]
    assert len(frames) >= 3, out  # a few frames a second (not a tty: one after another)
    assert "Traceback" not in err
    assert "dg1" in frames[-1] and "489.500" in frames[-1], frames[-1]


# ------------------------------------------------------------------------------------
# the fake system (run as a script)
# ------------------------------------------------------------------------------------
def _block(rows: list[dict]) -> tuple[list[str], list[float]]:
    """Rows (scalars / arrays) -> block channel names 'key[j,...]' and values, C order."""
    import numpy as np

    names: list[str] = []
    values: list[float] = []
    for key in rows[0]:
        a = np.array([r[key] for r in rows], dtype=float)
        for idx in np.ndindex(*a.shape):
            names.append(f"{key}[{','.join(map(str, idx))}]")
        values.extend(a.reshape(-1).tolist())
    return names, values


def fake_system() -> None:  # pragma: no cover - runs in the subprocess
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from lrmpc_ros.common import signals
    from lrmpc_ros.ros_common import qos, wire
    from lrmpc_ros.ros_common.diagnostics import attach_health

    rclpy.init()
    plant = Node("fake_plant")
    ctl = Node("fake_lrmpc", namespace="/dg1")
    thermo = Node("thermo", namespace="/aux")
    pub_meas = plant.create_publisher(JointState, "/dg1/measurement", qos.LOCKSTEP)
    pub_status = plant.create_publisher(JointState, "/dg1/controller_status", qos.RECORD)
    pub_truth = plant.create_publisher(JointState, "/dg1/plant_truth", qos.RECORD)
    pub_ref = plant.create_publisher(JointState, "/dg1/reference", qos.LATCHED)
    pub_clock = plant.create_publisher(Clock, "/clock", qos.CLOCK)
    latched = QoSProfile(
        depth=1, durability=qos.LATCHED.durability, reliability=qos.LATCHED.reliability
    )
    pub_temp = thermo.create_publisher(Float64, "/aux/temperature", latched)
    pub_temp.publish(Float64(data=21.5))
    sub = ctl.create_subscription(JointState, "/dg1/measurement", lambda m: None, qos.LOCKSTEP)
    attach_health(ctl, "dg1", inputs={"measurement": sub}, period_s=0.5)
    ref = JointState(name=["v_d", "v_q", "omega"], position=[489.9, 0.0, 2 * math.pi * F0])
    ref.header.frame_id = "dg1/dq"
    pub_ref.publish(ref)
    meas_w = wire.JointStateSerializer("dg1/dq", signals.MEASUREMENT_CHANNELS)
    block_w = wire.JointStateSerializer("dg1/dq")
    k = [0]
    w = 2 * math.pi * F0
    dt = T_S / SUBSTEPS

    def tick() -> None:
        n = k[0]
        t = n * T_S
        theta = (w * t) % (2 * math.pi)
        pub_meas.publish(meas_w.fill(t, [n, t, 489.5, 0.5, 10.0, -2.0, 300.0, 20.0, theta]))
        pub_clock.publish(Clock(clock=wire.stamp(t)))
        if (n + 1) % 10 == 0:
            k0 = n - 9
            rows = [
                {
                    "k": k0 + j,
                    "t": (k0 + j) * T_S,
                    "status": 0,
                    "step_time_us": 45.0,
                    "r": [489.9, 0.0],
                    "gp_mean": [300.0, 20.0],
                    "gp_radius": [6.0, 4.0],
                    "margin.v_d": 1.25,
                    "margin.u": 3.5,
                }
                for j in range(10)
            ]
            names, values = _block(rows)
            pub_status.publish(block_w.fill(k0 * T_S, values, names))
            trows = []
            for j in range(10):
                tf = (np.arange(SUBSTEPS) + (k0 + j) * SUBSTEPS) * dt
                abc = [
                    400 * np.cos(w * tf - p) + 400 * H5 * np.cos(5 * (w * tf - p))
                    for p in (0, 2 * math.pi / 3, -2 * math.pi / 3)
                ]
                trows.append(
                    {
                        "step": k0 + j,
                        "t": (k0 + j) * T_S,
                        "missed": 0.0,
                        "t_fine": tf,
                        "v_abc": np.array(abc),
                    }
                )
            names, values = _block(trows)
            pub_truth.publish(block_w.fill(k0 * T_S, values, names))
        k[0] += 1

    plant.create_timer(1.0 / RATE_HZ, tick)
    ex = SingleThreadedExecutor()
    for node in (plant, ctl, thermo):
        ex.add_node(node)
    print("ready", flush=True)
    try:
        ex.spin()
    except (KeyboardInterrupt, Exception):  # noqa: BLE001 - SIGTERM / shutdown
        pass


if __name__ == "__main__":  # pragma: no cover
    if "--fake-system" in sys.argv:
        import signal

        signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
        fake_system()
