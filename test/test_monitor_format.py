"""lrmpc-monitor without a ROS graph: message formatting, channel decoding, rate statistics
and the dashboard frame (rendered to a string). Messages are rosbags' classes (no rclpy)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from lrmpc_ros.apps.monitor import dashboard as D
from lrmpc_ros.apps.monitor import echo as E
from lrmpc_ros.apps.monitor import hz as HZ
from lrmpc_ros.apps.monitor import units as U
from lrmpc_ros.common import codec as C

MEAS = ["step", "t", "v_d", "v_q", "i_fd", "i_fq", "i_od", "i_oq", "theta"]


@pytest.fixture(scope="module")
def ts():
    from lrmpc_ros.apps.monitor.record import jazzy_typestore

    return jazzy_typestore()


def joint_state(ts, t, names, values, frame="dg1/dq"):
    T = ts.types
    ns = int(round(t * 1e9))
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
            frame_id=frame,
        ),
        name=list(names),
        position=np.asarray(values, float),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )


# ---- units and channels ------------------------------------------------------------
def test_units_and_aliases():
    assert U.unit_of("v_d") == "V" and U.unit_of("i_od") == "A" and U.unit_of("t") == "s"
    assert U.unit_of("x_meas[2]") == "A" and U.alias_of("x_meas[2]") == "i_fd"
    assert U.unit_of("x_meas[7,0]") == "V" and U.alias_of("x_meas[7,1]") == "v_q"  # block
    assert U.unit_of("step_time_us[3]") == "us" and U.unit_of("margin.u") == "V"
    assert U.unit_of("qp_time_us") == "us" and U.unit_of("post_step_us[2]") == "us"
    assert U.unit_of("var[0,1]") == "A^2" and U.unit_of("n_samples.0:int") == ""
    assert U.alias_of("r[1]") == "v_q*" and U.alias_of("gp_mean[0]") == "i_od"
    assert U.unit_of("hyperparameters.0.sigma_n") == "A"
    assert U.unit_of("unknown_thing") == ""
    assert U.is_integer_channel("k[4]") and U.is_integer_channel("valid:bool")
    assert not U.is_integer_channel("v_d")


def test_channels_decode_rows_and_blocks():
    d = C.decode(
        ["k", "t", "r[0]", "r[1]", "A[0,0]", "A[0,1]", "A[1,0]", "A[1,1]"],
        [3, 0.1, 5, 6, 1, 2, 3, 4],
    )
    assert d["k"] == 3.0 and d["r"].tolist() == [5, 6]
    assert d["A"].tolist() == [[1, 2], [3, 4]]
    assert C.rows(["k", "t"], [1, 2], "k") == [{"k": 1.0, "t": 2.0}]
    names = [
        "k[0]",
        "k[1]",
        "status[0]",
        "status[1]",
        "r[0,0]",
        "r[0,1]",
        "r[1,0]",
        "r[1,1]",
        "margin.u[0]",
        "margin.u[1]",
    ]
    rows = C.rows(names, [10, 11, 0, 2, 1, 2, 3, 4, 0.5, 0.6], "k")
    assert [r["k"] for r in rows] == [10.0, 11.0]
    assert rows[1]["status"] == 2.0 and rows[1]["r"].tolist() == [3, 4]
    assert rows[0]["margin.u"] == 0.5


# ---- echo --------------------------------------------------------------------------
def test_echo_joint_state_named_channels_with_units(ts):
    msg = joint_state(ts, 0.0125, MEAS, [50, 0.0125, 489.9, -0.25, 10.5, -2.0, 300.0, 20.0, 1.5])
    text = E.format_message(msg)
    lines = text.splitlines()
    assert lines[0] == "stamp: 0.012500000  # s"
    assert lines[1] == "frame_id: dg1/dq"
    assert "  step:  50" in lines
    assert "  v_d:   489.9  # V" in lines
    assert "  i_od:  300  # A" in lines
    assert "  theta: 1.5  # rad" in lines
    sel = E.format_message(msg, E.parse_fields(["v_*", "i_od"]))
    assert "v_d:" in sel and "v_q:" in sel and "i_od:" in sel and "theta" not in sel
    block = joint_state(ts, 0.0, ["x_meas[0,0]", "x_meas[0,1]", "x_meas[1,0]"], [1, 2, 3])
    sel = E.format_message(block, ["x_meas[0,*"])
    assert "x_meas[0,0]" in sel and "x_meas[0,1]" in sel and "x_meas[1,0]" not in sel


def test_echo_status_row_names_status_and_aliases(ts):
    msg = joint_state(
        ts,
        0.0,
        ["k", "status", "x_meas[0]", "x_meas[2]", "step_time_us"],
        [7, 2, 489.0, 11.0, 42.5],
    )
    text = E.format_message(msg)
    assert re.search(r"status: +2 \(ancillary\)", text), text
    assert re.search(r"x_meas\[2\]: +11  # A i_fd", text), text
    assert "step_time_us: 42.5  # us" in text


def test_echo_generic_message_is_yaml_like(ts):
    T = ts.types
    st = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=1,
        name="/dg1/lrmpc: health",
        message="stale input: measurement (2.0 s)",
        hardware_id="dg1",
        values=[T["diagnostic_msgs/msg/KeyValue"](key="fallbacks", value="3")],
    )
    arr = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=2, nanosec=5), frame_id=""
        ),
        status=[st],
    )
    text = E.format_message(arr)
    assert text.splitlines()[:6] == [
        "header:",
        "  stamp:",
        "    sec: 2",
        "    nanosec: 5",
        "  frame_id: ''",
        "status:",
    ]
    assert "- level: 1" in text and "  name: '/dg1/lrmpc: health'" in text
    assert "  - key: fallbacks" in text and "    value: 3" in text
    assert "OK" not in text  # constants are not fields
    only = E.format_message(arr, ["status[0].message"])
    assert only == "status[0].message: 'stale input: measurement (2.0 s)'"
    raw = E.format_message(joint_state(ts, 1.0, ["a"], [1.0]), raw=True)
    assert "name: [a]" in raw and "position: [1]" in raw


def test_echo_csv_rows_under_one_header(ts):
    fmt = E.CsvFormatter(E.parse_fields(["step,v_d"]))
    out = []
    for k in range(3):
        out += fmt.lines(
            joint_state(ts, k * 250e-6, MEAS, [k, k * 250e-6, 489.0 + k, 0, 0, 0, 0, 0, 0])
        )
    assert out == ["stamp,step,v_d", "0.0,0,489.0", "0.00025,1,490.0", "0.0005,2,491.0"]
    generic = E.CsvFormatter(raw=True).lines(joint_state(ts, 1.5, ["a", "b"], [1.0, 2.0]))
    assert generic[0] == (
        "header.stamp.sec,header.stamp.nanosec,header.frame_id,name[0],"
        "name[1],position[0],position[1]"
    )
    assert generic[1] == "1,500000000,dg1/dq,a,b,1.0,2.0"


# ---- hz ----------------------------------------------------------------------------
def test_rate_window_statistics():
    rw = HZ.RateWindow(window=100)
    for i in range(200):
        rw.add(10.0 + 0.02 * i + (0.001 if i % 2 else 0.0), i * 250e-6)
    wall, sim = rw.stats()
    assert wall.n == 99 and abs(wall.rate_hz - 50.0) < 0.1
    assert abs(wall.min_s - 0.019) < 1e-9 and abs(wall.max_s - 0.021) < 1e-9
    assert abs(wall.std_s - 0.001) < 1e-6
    assert abs(sim.rate_hz - 4000.0) < 1e-6 and sim.std_s < 1e-12
    text = HZ.format_stats(wall, sim, rw.total)
    assert text.startswith("sim 4000.000 Hz (period 250.0 us") and "| wall 49.975 Hz" in text
    rw.add(20.0, 0.0)  # time went back: a new run, the window restarts
    assert rw.stats() == (None, None) and rw.out_of_order == 1


@pytest.mark.ros
def test_stamp_reader_reads_cdr_header():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 250_000
    read = HZ.stamp_reader(JointState)
    assert read(serialize_message(msg)) == pytest.approx(3.00025, abs=1e-12)
    from std_msgs.msg import Float64

    assert HZ.stamp_reader(Float64) is None


# ---- dashboard ---------------------------------------------------------------------
def _truth_block(k0: int, n: int, ns: int, f0: float, dt: float, h5: float = 0.05):
    """A plant_truth block (layout step[j], t[j], missed[j], t_fine[j,s], v_abc[j,p,s])."""
    names, vals = [], []
    names += [f"step[{j}]" for j in range(n)]
    vals += [float(k0 + j) for j in range(n)]
    names += [f"t[{j}]" for j in range(n)]
    vals += [(k0 + j) * ns * dt for j in range(n)]
    names += [f"missed[{j}]" for j in range(n)]
    vals += [0.0] * n
    tf = (np.arange(k0 * ns, (k0 + n) * ns) * dt).reshape(n, ns)
    names += [f"t_fine[{j},{s}]" for j in range(n) for s in range(ns)]
    vals += tf.reshape(-1).tolist()
    w = 2 * math.pi * f0
    abc = np.stack(
        [
            400 * np.cos(w * tf - p) + 400 * h5 * np.cos(5 * (w * tf - p))
            for p in (0, 2 * math.pi / 3, -2 * math.pi / 3)
        ],
        axis=1,
    )  # (n, 3, ns)
    names += [f"v_abc[{j},{p},{s}]" for j in range(n) for p in range(3) for s in range(ns)]
    vals += abc.reshape(-1).tolist()
    return names, vals


def _status_block(k0: int, n: int, status=0):
    names, vals = [], []
    cols = {
        "k": [k0 + j for j in range(n)],
        "status": [status] * n,
        "step_time_us": [40.0 + j for j in range(n)],
    }
    for key, v in cols.items():
        names += [f"{key}[{j}]" for j in range(n)]
        vals += v
    for key, pair in (("r", (489.9, 0.0)), ("gp_mean", (300.0, 20.0)), ("gp_radius", (6.0, 4.0))):
        names += [f"{key}[{j},{i}]" for j in range(n) for i in range(2)]
        vals += [pair[i] for _ in range(n) for i in range(2)]
    for key, v in (("margin.v_d", 1.25), ("margin.u", 3.5)):
        names += [f"{key}[{j}]" for j in range(n)]
        vals += [v] * n
    return names, vals


def test_dashboard_frame_from_state():
    st = D.DashboardState(f0=60.0, thd_cycles=3, domain_id=42)
    dt = 25e-6  # 40 kHz fine samples, 10 per step of 250 us
    for blk in range(21):  # 210 steps = 3.15 cycles
        st.on_truth("dg1", *_truth_block(blk * 10, 10, 10, 60.0, dt), wall=100.0)
    for k in range(200):
        t = k * 250e-6
        th = (2 * math.pi * 60 * t) % (2 * math.pi)
        st.on_measurement("dg1", MEAS, [k, t, 489.5, 0.5, 0, 0, 300.0, 20.0, th], wall=100.0)
    for blk in range(20):
        st.on_status("dg1", *_status_block(blk * 10, 10, status=0 if blk < 19 else 2), wall=100.0)
    st.on_reference("dg1", ["v_d", "v_q", "omega"], [489.9, 0.0, 2 * math.pi * 59.9], 100.0)
    st.on_diagnostics(
        [
            ("/dg1/lrmpc: health", 1, "stale input: measurement (2.5 s)", {}),
            (
                "/plant_sim: health",
                0,
                "running",
                {"latency.dg1.median_us": "812.4", "latency.dg1.p99_us": "2400.0"},
            ),
            ("/plant_sim", 0, "running", {"ready": "true"}),
        ],
        wall=99.5,
    )
    st.now = 100.5
    thd, src = D.running_thd(st.dgs["dg1"], 60.0, 3)
    assert thd == pytest.approx(5.0, abs=1e-9) and src == "abc, 3 cyc"
    frame = D.render(st)
    assert isinstance(frame, str) and "\x1b" not in frame
    lines = frame.splitlines()
    assert lines[0].startswith("lrmpc-monitor dashboard  |  domain 42  |  sim t 0.049750 s")
    row = next(ln for ln in lines if ln.startswith("dg1") and "(abc, 3 cyc)" in ln)
    assert row.split()[:6] == ["dg1", "489.500", "489.900", "0.500", "0.000", "5.000"]
    power = lines[lines.index(next(ln for ln in lines if ln.startswith("POWER"))) + 1].split()
    # P = 1.5 (v_d i_od + v_q i_oq), Q = 1.5 (v_q i_od - v_d i_oq), in kW / kvar
    assert power[1] == f"{1.5 * (489.5 * 300 + 0.5 * 20) / 1e3:.2f}"
    assert power[2] == f"{1.5 * (0.5 * 300 - 489.5 * 20) / 1e3:.2f}"
    assert power[3] == "59.900"
    gp = lines[lines.index(next(ln for ln in lines if ln.startswith("GP"))) + 1].split()
    assert gp == ["dg1", "300.00", "12.00", "20.00", "8.00"]
    ctl = lines[lines.index(next(ln for ln in lines if ln.startswith("CONTROL"))) + 1].split()
    solve = [40.0 + j for j in range(10)] * 20
    assert ctl[:3] == ["dg1", "ancillary", f"{np.median(solve):.1f}"]
    assert ctl[3] == f"{np.percentile(solve, 99):.1f}"
    # fallbacks, missed, steps, then the plant's command latency (median, p99)
    assert ctl[4:] == ["10", "0", "200", "812", "2400"]
    marg = lines[lines.index(next(ln for ln in lines if ln.startswith("MARGINS")))]
    assert "v_d [V]" in marg and "u [V]" in marg
    assert lines[lines.index(marg) + 1].split() == ["dg1", "1.250", "3.500"]
    assert any(ln.split()[:2] == ["WARN", "/dg1/lrmpc:"] for ln in lines)
    assert any(ln.split()[:3] == ["OK", "/plant_sim", "running"] for ln in lines)
    colored = D.render(st, color=True)
    assert "\x1b[33m" in colored  # WARN in yellow


def test_dashboard_thd_from_measurement_and_restart():
    st = D.DashboardState(f0=60.0)
    w = 2 * math.pi * 60
    for k in range(400):  # v_abc = 400 cos + 4 % 7th harmonic, seen through dq at 4 kHz
        t = k * 250e-6
        th = w * t
        va = 400 * np.cos(th) + 16 * np.cos(7 * th)
        vb = 400 * np.cos(th - 2 * np.pi / 3) + 16 * np.cos(7 * (th - 2 * np.pi / 3))
        vc = 400 * np.cos(th + 2 * np.pi / 3) + 16 * np.cos(7 * (th + 2 * np.pi / 3))
        alpha, beta = (2 * va - vb - vc) / 3, (vb - vc) / np.sqrt(3)
        vd, vq = np.cos(th) * alpha + np.sin(th) * beta, -np.sin(th) * alpha + np.cos(th) * beta
        st.on_measurement("dg2", MEAS, [k, t, vd, vq, 0, 0, 0, 0, th % (2 * np.pi)], wall=1.0)
    thd, src = D.running_thd(st.dgs["dg2"], 60.0, 3)
    assert thd == pytest.approx(4.0, abs=1e-6) and src.startswith("meas, 3 cyc, h<=")
    st.on_measurement("dg2", MEAS, [0, 0.0, 480, 0, 0, 0, 0, 0, 0], wall=2.0)  # new run
    d = st.dgs["dg2"]
    assert d.step == 0 and len(d.meas_abc) == 1
    assert D.running_thd(d, 60.0, 3)[0] is None
    st.now = 10.0
    frame = D.render(st)
    assert "dg2" in frame and "480.000" in frame


def test_dashboard_empty_frame():
    frame = D.render(D.DashboardState())
    assert "waiting for /<dg>/measurement" in frame and "0 DGs" in frame


def test_ring_buffer_keeps_the_latest_rows():
    r = D.Ring(5, 1)
    r.extend(np.arange(3.0)[:, None])
    r.extend(np.arange(3.0, 9.0)[:, None])
    assert r.last(5)[:, 0].tolist() == [4, 5, 6, 7, 8]
    r.extend(np.arange(9.0, 20.0)[:, None])
    assert r.last(3)[:, 0].tolist() == [17, 18, 19] and len(r) == 5


def test_types_missing_from_the_store_come_from_installed_msg_files():
    """A type the typestore lacks is read from share/<pkg>/msg (dependencies first) and
    hashes exactly as the Jazzy definition (what the live publishers announce)."""
    from rosbags.typesys import Stores, get_typestore

    from lrmpc_ros.apps.monitor.record import ensure_type, jazzy_typestore

    ts = get_typestore(Stores.EMPTY)
    try:
        ensure_type(ts, "diagnostic_msgs/msg/DiagnosticArray")
    except ValueError as exc:
        pytest.skip(f"message definitions not installed here: {exc}")
    assert {
        "diagnostic_msgs/msg/DiagnosticStatus",
        "diagnostic_msgs/msg/KeyValue",
        "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time",
    } <= set(ts.fielddefs)
    jazzy = jazzy_typestore()
    for t in (
        "diagnostic_msgs/msg/DiagnosticArray",
        "sensor_msgs/msg/JointState",
        "rcl_interfaces/msg/Log",
    ):
        ensure_type(ts, t)
        assert ts.hash_rihs01(t) == jazzy.hash_rihs01(t), t
    with pytest.raises(ValueError, match="neither in the ROS 2 Jazzy typestore"):
        ensure_type(ts, "no_such_pkg/msg/Nothing")
