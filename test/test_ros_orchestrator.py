"""lrmpc-launch --mode ros: every node its own process. Same numbers as in-process, a dead
node fails the run naming it, and no process is ever left behind."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from lrmpc_ros.control.record_row import TIMING_FIELDS

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: ROS orchestrator tests skipped")

from conftest import ros_env, with_duration  # noqa: E402

from lrmpc_ros.apps.orchestrator import cli  # noqa: E402
from lrmpc_ros.apps.orchestrator.context import remove_stale_tmp_dirs  # noqa: E402
from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.planning import RosOptions  # noqa: E402
from lrmpc_ros.apps.orchestrator.processes import alive, group_members  # noqa: E402
from lrmpc_ros.apps.orchestrator.ros_mode import run_ros  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.common.config_paths import scenario_path  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def wait_gone(pids, timeout_s=10.0) -> list[int]:
    """PIDs still alive (or with a live process in their group) after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        left = [p for p in pids if alive(p) or group_members(p)]
        if not left or time.monotonic() > end:
            return left
        time.sleep(0.05)


@pytest.mark.parametrize("scenario, controller", [("ros-short", "lrmpc"), ("ros-two-dg", "pi")])
def test_ros_mode_equals_inprocess_and_cleans_up(data_dir, ros_domain, scenario, controller):
    path = data_dir / f"{scenario}.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, controller)
    ref, _ = run_inprocess(sc, controller, 1, settings, progress=False)
    res = run_ros(
        sc, str(path), controller, 1, settings, RosOptions(domain_id=ros_domain, progress=False)
    )
    assert res.status == "ok", res.message
    rec = res.record
    for dg in sc.dg_names:
        assert sorted(rec.dgs[dg]) == sorted(ref.dgs[dg])
        for key, x in ref.dgs[dg].items():
            if key in TIMING_FIELDS:  # wall time
                continue
            y = rec.dgs[dg][key]
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), (dg, key)
        assert res.ros["node_flags"][dg]["estimate_used"] == sc.n_steps - 1
    assert sorted(rec.fine) == sorted(ref.fine)
    for key, x in ref.fine.items():
        assert np.array_equal(x, rec.fine[key]), key
    assert rec.events == ref.events
    # every process ended by our SIGINT, cleanly, and nothing is left
    nodes = ["/plant_sim"] + [f"/{dg}/{n}" for dg in sc.dg_names for n in ("gp_estimator", "lrmpc")]
    assert res.exit_codes == dict.fromkeys(nodes, 0)
    assert wait_gone(res.pids, 2.0) == []
    assert res.tmp_dir and not Path(res.tmp_dir).exists()  # the params files are gone


def test_killed_node_fails_the_run_naming_it(data_dir, ros_domain, tmp_path):
    sc = load_scenario("single-dg-harmonic")
    settings = default_settings(sc.dg_names, "pi")

    def kill_controller_soon(procs):
        victim = next(r for r in procs.procs if r.launch.name == "/dg1/lrmpc")
        threading.Timer(0.3, os.kill, (victim.pid, signal.SIGKILL)).start()

    res = run_ros(
        sc,
        "single-dg-harmonic",
        "pi",
        0,
        settings,
        RosOptions(domain_id=ros_domain, progress=False, log_dir=tmp_path),
        on_started=kill_controller_soon,
    )
    assert res.status == "failed"
    assert res.failed_node == "/dg1/lrmpc"
    assert "node /dg1/lrmpc" in res.message and "code -9" in res.message
    assert res.exit_codes["/dg1/lrmpc"] == -signal.SIGKILL
    assert wait_gone(res.pids, 2.0) == []
    # the steps done are still summarised; the THD window [0.1, 0.2] s was not reached
    from lrmpc_ros.apps.orchestrator.ros_cli import failed_summary

    s = failed_summary(res, sc, "pi", 0)
    assert s["status"] == "failed" and s["failure"]["node"] == "/dg1/lrmpc"
    n = len(res.record.dgs["dg1"]["t"]) if res.record is not None else 0
    assert s["steps"] == n
    if n:  # (none only on a machine so loaded that no block came in 0.3 s)
        d = s["dgs"]["dg1"]
        assert d["thd_percent"] is None and "before the end of the THD window" in d["thd_reason"]


def test_cli_ros_mode_writes_outputs(data_dir, ros_domain, tmp_path):
    out = tmp_path / "out"
    rc = cli.main(
        [
            "--scenario",
            str(data_dir / "ros-short.yaml"),
            "--controller",
            "pi",
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--no-figures",
            "--quiet",
        ]
    )
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "ros" and s["status"] == "ok" and s["steps"] == 200
    assert s["dgs"]["dg1"]["missed_steps"] == 0
    assert (out / "report.md").is_file() and (out / "logs" / "dg1_lrmpc.log").is_file()
    assert s["ros"]["plant"]["steps"] == "200"


@pytest.mark.parametrize(
    "body, key",
    [
        ("pi:\n      f_current_hz: -3.0", "pi.f_current_hz"),
        ("pi:\n      f_current_hz: heavy", "pi.f_current_hz"),  # a string for a number
    ],
)
@pytest.mark.parametrize("mode", ["ros", "inprocess"])
def test_cli_bad_parameter_fails_before_any_node_naming_it(
    data_dir, ros_domain, tmp_path, capsys, mode, body, key
):
    """A bad params-file value ends lrmpc-launch with exit code 2 before anything runs,
    in both modes, naming the node and the key."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"/**/lrmpc:\n  ros__parameters:\n    {body}\n")
    out = tmp_path / "out"
    rc = cli.main(
        [
            "--mode",
            mode,
            "--scenario",
            str(data_dir / "ros-short.yaml"),
            "--controller",
            "pi",
            "--params-file",
            str(bad),
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert "/dg1/lrmpc" in err and key in err, err
    assert "started" not in err and not (out / "logs").exists()  # no node ever started


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_launcher_killed_or_interrupted_leaves_no_orphans(ros_domain, tmp_path, sig):
    """SIGKILL: the kernel (PR_SET_PDEATHSIG) stops the nodes. SIGINT (Ctrl-C): the launcher
    stops them itself, writes an 'interrupted' summary and exits 130."""
    out = tmp_path / "out"
    # 2 s simulated (8000 steps): still running when the signal comes, also with the pi
    # controller's loop at ~0.3 ms a step (the shipped 800 steps can end within 0.2 s)
    long_run = with_duration(scenario_path("single-dg-harmonic"), 2.0, tmp_path)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lrmpc_ros.apps.orchestrator.cli",
            "--mode",
            "ros",
            "--controller",
            "pi",
            "--scenario",
            str(long_run),
            "--out",
            str(out),
            "--no-figures",
        ],
        env=ros_env(ros_domain),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 120
        for line in p.stderr:  # "  started /dg1/lrmpc (pid 1234)", one line per node
            m = re.search(r"started (\S+) \(pid (\d+)\)", line)
            if m:
                pids.append(int(m.group(2)))
            if len(pids) == 3:
                break
        plant_log = out / "logs" / "plant_sim.log"
        while "run started" not in (plant_log.read_text() if plant_log.exists() else ""):
            assert time.monotonic() < deadline and p.poll() is None, "the run did not start"
            time.sleep(0.05)
        time.sleep(0.2)  # mid-run
        p.send_signal(sig)
        rc = p.wait(timeout=60)
        assert wait_gone(pids, 10.0) == [], "node processes outlived the launcher"
        if sig == signal.SIGINT:
            assert rc == 130
            s = json.loads((out / "summary.json").read_text())
            assert s["status"] == "interrupted"
        else:  # a SIGKILLed launcher leaves its temp dir; the next launch removes it
            stale = list(Path(tempfile.gettempdir()).glob(f"lrmpc-ros-{p.pid}-*"))
            assert len(stale) == 1 and (stale[0] / "params" / "dg1_lrmpc.yaml").is_file(), stale
            remove_stale_tmp_dirs()
            assert not stale[0].exists()
    finally:
        if p.poll() is None:
            p.kill()
        for pid in pids:  # never leave anything behind, even if the test failed
            try:
                os.killpg(pid, signal.SIGKILL)
            except OSError:
                pass


def read_bag_strictly(bag: Path) -> tuple[dict[str, int], dict[str, list], set[str]]:
    """(messages per topic, offered QoS per topic, chunk compressions) of a bag, every
    message decoded by rosbags' AnyReader and again by mcap-ros2-support: any error of
    either raises (rosbags refuses more than 3 trailing bytes: no re-serialized padding)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        offered = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    decoded: dict[str, int] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        mcap = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, _msg in mcap.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
        compressions = {c.compression for c in mcap.get_summary().chunk_indexes}
    assert decoded == counts
    return counts, offered, compressions


def test_cli_record_writes_a_bag_that_reproduces_the_summary(data_dir, ros_domain, tmp_path):
    """lrmpc-launch --record: the rosbag2 (MCAP, zstd chunks) holds every topic of the run
    as it came off the wire, with its publishers' QoS, reads with zero errors through
    rosbags and mcap-ros2-support, and lrmpc-report recomputes the live run's THD, errors
    and tube margins exactly."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from lrmpc_ros.apps.report import cli as report_cli

    out = tmp_path / "out"
    rc = cli.main(
        [
            "--scenario",
            str(data_dir / "ros-short.yaml"),
            "--controller",
            "lrmpc",
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--no-figures",
            "--quiet",
            "--record",
        ]
    )
    assert rc == 0
    counts, offered, compressions = read_bag_strictly(out / "bag")
    n = load_scenario(data_dir / "ros-short.yaml").n_steps
    assert counts["/dg1/measurement"] == counts["/dg1/command"] == n
    # the estimates FOR steps 1 .. n-1 (the controller used them); the one FOR step n may
    # come after the run's last block, when the recording has ended
    assert counts["/dg1/gp_estimate"] in (n - 1, n)
    assert counts["/dg1/plant_truth"] == n // 10  # every 10 steps, by step count
    # the controller's rows: blocks of 10, and a shorter one whenever its loop stalls for
    # 50 ms (an idle flush: a loaded machine adds messages, not rows); that every row is
    # in the bag is the report's exact recomputation below
    assert n // 10 <= counts["/dg1/controller_status"] <= n
    for topic in ("/clock", "/plant/start", "/plant/done", "/plant/run", "/diagnostics"):
        assert counts[topic] >= 1, topic
    assert compressions == {"zstd"}
    (lockstep,) = offered["/dg1/measurement"]  # one publisher, the plant: what it offers
    assert lockstep.reliability.value == ReliabilityPolicy.RELIABLE.value
    assert lockstep.durability.value == DurabilityPolicy.TRANSIENT_LOCAL.value
    (clock,) = offered["/clock"]
    assert clock.reliability.value == ReliabilityPolicy.BEST_EFFORT.value
    assert report_cli.main([str(out / "bag")]) == 0
    live = json.loads((out / "summary.json").read_text())["dgs"]["dg1"]
    again = json.loads((out / "bag-report" / "summary.json").read_text())
    assert again["status"] == "ok"
    for key in ("thd_percent", "v_d_rms_error", "v_q_rms_error", "fallbacks", "tube"):
        assert again["dgs"]["dg1"][key] == live[key], key


@pytest.mark.slow
def test_four_dg_droop_through_the_nodes(ros_domain, tmp_path):
    """The whole four-DG scenario as 13 processes (plant + per DG droop and lrmpc) over
    DDS: every DG under 5 % THD, active power shared within 2 % of the droop ratios."""
    out = tmp_path / "out"
    rc = cli.main(
        [
            "--scenario",
            "four-dg-droop",
            "--controller",
            "mpc",
            "--out",
            str(out),
            "--domain-id",
            str(ros_domain),
            "--no-figures",
            "--quiet",
        ]
    )
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "ros" and s["status"] == "ok"
    assert set(s["dgs"]) == {"dg1", "dg2", "dg3", "dg4"}
    for dg, d in s["dgs"].items():
        assert d["thd_percent"] < 5.0, dg
        assert d["missed_steps"] == 0 and d["fallbacks"] == 0, dg
    sh = s["sharing"]
    for got, want in zip(sh["p_ratio"], sh["p_ratio_expected"], strict=True):
        assert abs(got / want - 1) < 0.02
