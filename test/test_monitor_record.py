"""rosbag2 (MCAP) recording: round trip through rosbags, SIGINT/SIGTERM keep everything,
and lrmpc-report from a recording of the full system equals the live run's summary."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import next_ros_domain, ros_env, script_command

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
F0, T_S, SUBSTEPS = 60.0, 250e-6, 10


def _monitor_cmd() -> list[str]:
    return script_command("lrmpc-monitor", "lrmpc_ros.apps.monitor.cli")


def _truth_blocks(n_blocks: int, h7: float = 0.03):
    """plant_truth-like blocks (step[j], t_fine[j,s], v_abc[j,p,s]) with a 7th harmonic."""
    w = 2 * math.pi * F0
    dt = T_S / SUBSTEPS
    out = []
    for b in range(n_blocks):
        names, values = [], []
        steps = np.arange(b * 10, b * 10 + 10)
        tf = (steps[:, None] * SUBSTEPS + np.arange(SUBSTEPS)) * dt
        abc = np.stack(
            [
                400 * np.cos(w * tf - p) + 400 * h7 * np.cos(7 * (w * tf - p))
                for p in (0, 2 * math.pi / 3, -2 * math.pi / 3)
            ],
            axis=1,
        )
        for key, a in (("step", steps.astype(float)), ("t_fine", tf), ("v_abc", abc)):
            for idx in np.ndindex(*a.shape):
                names.append(f"{key}[{','.join(map(str, idx))}]")
            values.extend(a.reshape(-1).tolist())
        out.append((float(steps[0] * T_S), names, values))
    return out


def _abc_of(blocks) -> np.ndarray:
    from lrmpc_ros.common import codec as C

    rows = [r for names, values in blocks for r in C.rows(names, values, "step")]
    return np.concatenate([r["v_abc"] for r in rows], axis=1)


def _publishers(ctx):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from lrmpc_ros.ros_common import qos

    node = Node("bag_source", context=ctx)
    pubs = {
        "/dg1/plant_truth": node.create_publisher(JointState, "/dg1/plant_truth", qos.RECORD),
        "/plant/done": node.create_publisher(DiagnosticStatus, "/plant/done", qos.LATCHED),
        "/clock": node.create_publisher(Clock, "/clock", qos.CLOCK),
        "/aux/value": node.create_publisher(Float64, "/aux/value", qos.RECORD),
    }
    done = DiagnosticStatus(
        level=DiagnosticStatus.OK,
        name="/plant_sim",
        message="done",
        hardware_id="test",
        values=[KeyValue(key="steps", value="200")],
    )
    return node, pubs, done


def _record_own_messages(bag: Path, blocks) -> dict[str, list]:
    """Publish ``blocks`` as /dg1/plant_truth (with /plant/done, /clock and a Float64
    topic) and record them with the monitor's Recorder into ``bag``; what was sent."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64

    from lrmpc_ros.apps.monitor import graph as G
    from lrmpc_ros.apps.monitor import record as R
    from lrmpc_ros.ros_common import wire

    domain = next_ros_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    sent: dict[str, list] = {k: [] for k in ("/dg1/plant_truth", "/aux/value")}
    try:
        src, pubs, done = _publishers(ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(src)
        with G.session(domain, "localhost", handle_signals=False) as s:
            writer = R.BagWriter(bag)
            rec = R.Recorder(s.node, writer, run_meta=False)
            end = time.monotonic() + 10
            while len(rec.subs) < 4 and time.monotonic() < end:
                rec.scan()
                s.spin_for(0.1)
            assert set(rec.subs) >= set(pubs), (rec.subs, rec.skipped)
            pubs["/plant/done"].publish(done)
            w = wire.JointStateSerializer("dg1/dq")
            for i, (t0, names, values) in enumerate(blocks):
                msg = w.fill(t0, values, names)
                pubs["/dg1/plant_truth"].publish(msg)
                sent["/dg1/plant_truth"].append((t0, list(names), list(values)))
                f = Float64(data=float(i) + 0.5)
                pubs["/aux/value"].publish(f)
                sent["/aux/value"].append(f.data)
                pubs["/clock"].publish(Clock(clock=wire.stamp(t0)))
                s.spin_once(0.01)
            end = time.monotonic() + 10
            while (
                writer.counts["/dg1/plant_truth"] < len(blocks)
                or writer.counts["/aux/value"] < len(blocks)
            ) and time.monotonic() < end:
                s.spin_once(0.05)
            writer.close()
            writer.close()  # idempotent
        ex.shutdown()
        src.destroy_node()
    finally:
        ctx.try_shutdown()
    return sent


def test_bag_roundtrip_of_own_messages(tmp_path):
    """Record live topics in-process, reopen with rosbags (and the mcap ROS 2 decoder):
    types, definitions, hashes, every message, and the THD of the recorded waveform."""
    from rosbags.rosbag2 import Reader

    from lrmpc_ros.apps.monitor import record as R
    from lrmpc_ros.common import metrics

    blocks = _truth_blocks(21)
    bag = tmp_path / "own.bag"
    sent = _record_own_messages(bag, blocks)

    ts = R.jazzy_typestore()
    got: dict[str, list] = {}
    with Reader(bag) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/dg1/plant_truth"].msgtype == "sensor_msgs/msg/JointState"
        assert conns["/plant/done"].msgtype == "diagnostic_msgs/msg/DiagnosticStatus"
        assert conns["/clock"].msgtype == "rosgraph_msgs/msg/Clock"
        assert conns["/aux/value"].msgtype == "std_msgs/msg/Float64"
        for c in conns.values():
            assert c.digest == ts.hash_rihs01(c.msgtype)  # what the live publishers announce
            assert c.msgdef.data  # the definition is in the bag (Foxglove, PlotJuggler)
            assert c.ext.offered_qos_profiles
        assert conns["/clock"].ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
        for c, _t, raw in reader.messages():
            got.setdefault(c.topic, []).append(bytes(raw))
    # every message, in order, equal field by field (stored as received on the wire)
    truth = [ts.deserialize_cdr(x, "sensor_msgs/msg/JointState") for x in got["/dg1/plant_truth"]]
    assert len(truth) == len(blocks)
    for m, (t0, names, values) in zip(truth, sent["/dg1/plant_truth"], strict=True):
        assert list(m.name) == names and m.position.tolist() == values
        assert m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 == pytest.approx(t0, abs=1e-9)
        assert m.header.frame_id == "dg1/dq"
    assert [ts.deserialize_cdr(x, "std_msgs/msg/Float64").data for x in got["/aux/value"]] == sent[
        "/aux/value"
    ]
    assert len(got["/plant/done"]) == 1
    dmsg = ts.deserialize_cdr(got["/plant/done"][0], "diagnostic_msgs/msg/DiagnosticStatus")
    assert dmsg.hardware_id == "test" and dmsg.values[0].value == "200"
    assert len(got.get("/clock", [])) >= 1  # best effort: all or most

    # the THD of the recorded waveform = the THD of the published one
    recorded = []
    for raw in got["/dg1/plant_truth"]:
        m = ts.deserialize_cdr(raw, "sensor_msgs/msg/JointState")
        recorded.append((list(m.name), m.position))
    fs = SUBSTEPS / T_S
    n = 2000  # 3 cycles at 40 kHz
    live = np.mean(metrics.thd(_abc_of([(nm, v) for _, nm, v in blocks])[:, :n], fs, F0))
    back = np.mean(metrics.thd(_abc_of(recorded)[:, :n], fs, F0))
    assert back == live and live == pytest.approx(3.0, abs=1e-9)

    # the mcap ROS 2 decoder (what Foxglove-like tools use) reads the same file
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_file = next(bag.glob("*.mcap"))
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [
            (ch.topic, msg)
            for _s, ch, _m, msg in reader.iter_decoded_messages(topics=["/dg1/plant_truth"])
        ]
    assert len(decoded) == len(blocks)
    assert list(decoded[0][1].name) == blocks[0][1]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_record_subprocess_closes_cleanly_on_signal(tmp_path, sig):
    """Nothing recorded is lost: the bag of an interrupted recorder reopens complete."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rosbags.rosbag2 import Reader
    from std_msgs.msg import Float64

    from lrmpc_ros.ros_common import qos

    domain = next_ros_domain()
    bag = tmp_path / "sig.bag"
    # published before the recorder: within the writer's history, with room for the live
    # ones that follow while it is still being delivered (keep-last drops the oldest)
    n = qos.RECORD_DEPTH - 100
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    proc = None
    try:
        src, pubs, done = _publishers(ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(src)
        # published before the recorder exists: the RECORD/LATCHED histories deliver them
        pubs["/plant/done"].publish(done)
        for i in range(n):
            pubs["/aux/value"].publish(Float64(data=float(i)))
        proc = subprocess.Popen(
            _monitor_cmd()
            + ["record", "--out", str(bag), "/aux/value", "/plant/done", "--no-run-meta"],
            env=ros_env(domain),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        end = time.monotonic() + 20
        while pubs["/aux/value"].get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert pubs["/aux/value"].get_subscription_count() >= 1, "recorder never subscribed"
        for i in range(n, n + 100):  # and some live ones
            pubs["/aux/value"].publish(Float64(data=float(i)))
            ex.spin_once(timeout_sec=0.002)
        assert pubs["/aux/value"].wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        time.sleep(0.3)
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
        ex.shutdown()
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        ctx.try_shutdown()
    assert proc.returncode == 0, out
    assert "messages on 2 topics written" in out, out
    ts = __import__("lrmpc_ros.apps.monitor.record", fromlist=["x"]).jazzy_typestore()
    values = []
    with Reader(bag) as reader:
        assert reader.message_count == n + 100 + 1
        for c, _t, raw in reader.messages():
            if c.topic == "/aux/value":
                values.append(ts.deserialize_cdr(raw, c.msgtype).data)
    assert values == [float(i) for i in range(n + 100)]


# ------------------------------------------------------------------------------------
# the full system: lrmpc-launch --mode ros recorded by lrmpc-monitor record
# ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_full_system_report_from_bag_equals_live_summary(tmp_path):
    """lrmpc-report on a recording of a real ROS-mode run gives the live summary.json
    (every per-DG metric, THD first).

    The plant runs free at a real-time factor that makes the run last ~4 s: a participant
    that exists already (the recorder) may take up to Fast DDS's 3 s announcement period
    to discover a new one (measured here), and it must match the plant's writers before
    the plant exits (their transient-local history then delivers every step)."""
    domain = next_ros_domain()
    env = ros_env(domain)
    bag = tmp_path / "run.bag"
    live = tmp_path / "live"
    rec = subprocess.Popen(
        _monitor_cmd() + ["record", "--out", str(bag)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(1.0)
        run = subprocess.run(
            script_command("lrmpc-launch", "lrmpc_ros.apps.orchestrator.cli")
            + [
                "--mode",
                "ros",
                "--scenario",
                str(ROOT / "test/data/ros-short.yaml"),
                "--controller",
                "lrmpc",
                "--domain-id",
                str(domain),
                "--out",
                str(live),
                "--plant-mode",
                "free",
                "--real-time-factor",
                "0.0125",
                "--no-figures",
                "--quiet",
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        time.sleep(0.5)
        rec.send_signal(signal.SIGINT)
        rec_out, _ = rec.communicate(timeout=30)
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, rec_out
    assert run.returncode == 0, f"the live ROS-mode run failed: {run.stderr or run.stdout}"
    live_summary = json.loads((live / "summary.json").read_text())
    out = tmp_path / "from-bag"
    rep = subprocess.run(
        script_command("lrmpc-report", "lrmpc_ros.apps.report.cli")
        + [str(bag), "--out", str(out), "--no-figures"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rep.returncode == 0, rep.stderr + rep.stdout
    bag_summary = json.loads((out / "summary.json").read_text())
    assert bag_summary["status"] == "ok"
    for key in ("scenario", "controller", "mode", "seed", "steps", "sim_time_s"):
        assert bag_summary[key] == live_summary[key], key
    for dg, d in live_summary["dgs"].items():
        assert bag_summary["dgs"][dg]["thd_percent"] == d["thd_percent"], dg
        assert bag_summary["dgs"][dg] == d, dg
    per_dg = (out / "report.md").read_text().split("## Per DG")[1].split("##")[0]
    for dg, d in live_summary["dgs"].items():  # each DG's row carries its THD
        row = next(ln for ln in per_dg.splitlines() if ln.startswith(f"| {dg} |"))
        assert row.split("|")[2].strip() == f"{d['thd_percent']:.3f}", row


def test_bag_tap_writes_what_lrmpc_report_reads(tmp_path):
    """The orchestrator's Tap path: re-serialized messages (rclpy pads them, rosbags
    rejects that) and the run metadata come back through lrmpc-report's reader."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    from lrmpc_ros.apps.monitor.record import BagTap, read_run_meta
    from lrmpc_ros.apps.report.bag import read_bag
    from lrmpc_ros.ros_common import wire
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(str(ROOT / "test/data/ros-short.yaml"))
    tap = BagTap.for_run(tmp_path / "tap.bag", sc, "lrmpc", 3)
    assert tap.topics() == []  # none given: the collector subscribes none for it
    from lrmpc_ros.common import codec

    w = wire.JointStateSerializer("dg1/dq")
    row_codec = codec.RowCodec()
    for k0 in range(0, 40, 10):
        status = [
            {"k": k, "t": k * T_S, "u": np.zeros(2), "status": 0.0} for k in range(k0, k0 + 10)
        ]
        truth = [
            {
                "step": k,
                "t": k * T_S,
                "x": np.zeros(4),
                "u_applied": np.zeros(2),
                "missed": 0.0,
                "t_fine": np.zeros(10),
                "v_abc": np.zeros((3, 10)),
            }
            for k in range(k0, k0 + 10)
        ]
        for topic, rows in (("/dg1/controller_status", status), ("/dg1/plant_truth", truth)):
            names, values = row_codec.encode(codec.stack_rows(rows))
            tap.write(
                topic,
                "sensor_msgs/msg/JointState",
                w.fill(k0 * T_S, values, names),
                1000 + k0,
            )
    done = DiagnosticStatus(
        name="/plant_sim", hardware_id="ros-short", values=[KeyValue(key="steps", value="40")]
    )
    tap.write("/plant/done", "diagnostic_msgs/msg/DiagnosticStatus", serialize_message(done), 2000)
    tap.set_run_meta(timing={"wall_time_s": 1.5})
    tap.close()
    meta = read_run_meta(tmp_path / "tap.bag")
    assert meta["controller"] == "lrmpc" and meta["seed"] == 3 and meta["T_s"] == T_S
    assert meta["thd_window_s"] == [0.0, 0.05] and meta["timing"] == {"wall_time_s": 1.5}
    col, meta2, counts = read_bag(tmp_path / "tap.bag")
    assert meta2 == meta and col.dgs == ("dg1",)
    assert counts == {"/dg1/controller_status": 4, "/dg1/plant_truth": 4, "/plant/done": 1}
    assert sorted(col.status_msgs["dg1"]) == [0, 10, 20, 30]
    assert col.status_steps["dg1"] == col.truth_steps["dg1"] == 40
    assert col.steps_recorded() == col.done_steps() == 40
    assert list(col.truth_msgs["dg1"][10].position[:2]) == [10.0, 11.0]
