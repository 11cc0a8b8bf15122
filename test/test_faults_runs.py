"""Faults against whole ``lrmpc-launch --mode ros`` runs, every node its own process (the
rows of docs/faults.md that need real processes and sockets): garbage on every input topic
at a high rate, two runs on one domain, SIGTERM, a remote DG that disappears, and the
sockets a run binds. After each: no process of the run is left."""

from __future__ import annotations

import ipaddress
import json
import math
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: fault run tests skipped")

from conftest import DATA, ros_env, with_duration  # noqa: E402
from test_ros_orchestrator import wait_gone  # noqa: E402

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.apps.results.record import RunRecord  # noqa: E402
from lrmpc_ros.apps.results.summary import summarize  # noqa: E402
from lrmpc_ros.common.config_paths import config_dir  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LAUNCH = [sys.executable, "-m", "lrmpc_ros.apps.orchestrator.cli"]


class Launch:
    """An lrmpc-launch process; its stderr read on a thread (node PIDs, the lines)."""

    def __init__(self, args, env):
        self.proc = subprocess.Popen(
            [*LAUNCH, *args],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.pids: dict[str, int] = {}
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)
            m = re.search(r"started (\S+) \(pid (\d+)\)", line)
            if m:
                self.pids[m.group(1)] = int(m.group(2))

    def wait(self, timeout=240) -> int:
        rc = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=10)
        return rc

    def all_pids(self) -> list[int]:
        return [self.proc.pid, *self.pids.values()]

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        for pid in self.pids.values():  # never leave anything behind, even on failure
            try:
                os.killpg(pid, signal.SIGKILL)
            except OSError:
                pass


def _args(scenario, controller, out, domain, *extra):
    return [
        "--scenario",
        str(scenario),
        "--controller",
        controller,
        "--out",
        str(out),
        "--domain-id",
        str(domain),
        "--no-figures",
        "--quiet",
        *extra,
    ]


def _reference_summary(path: Path, controller: str, seed: int = 0) -> dict:
    sc = load_scenario(path)
    rec, _ = run_inprocess(sc, controller, seed, default_settings(sc.dg_names, controller), False)
    return json.loads(json.dumps(summarize(rec)))


def _wait_for(cond, timeout_s, what):
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.05)


# ---- garbage on every input topic at a high rate ---------------------------------------
class Flooder:
    """A participant of its own on the run's domain that learns the run id (/plant/run)
    and sends NaN, Inf, huge and malformed messages, with the run's frame and with
    others, on every topic any node of the run takes, ``rate_hz`` per topic: a few for
    every genuine message (the loop runs at a few hundred steps per second here). A
    flood faster than the nodes can refuse messages on two shared cores would only
    measure the machine (docs/faults.md: what the run id does not protect against)."""

    def __init__(self, domain: int, rate_hz: float = 500.0):
        self.domain = domain
        self.period = 1.0 / rate_hz
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import rclpy
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.context import Context
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from lrmpc_ros.common import signals
        from lrmpc_ros.ros_common import qos
        from lrmpc_ros.ros_common.node import make_executor

        ctx = Context()
        rclpy.init(context=ctx, domain_id=self.domain)
        node = Node("flooder", context=ctx)
        run = {}
        node.create_subscription(String, "/plant/run", lambda m: run.update(id=m.data), qos.LATCHED)
        js = {
            t: node.create_publisher(JointState, t, qos.LOCKSTEP)
            for t in (
                "/dg1/measurement",
                "/dg1/command",
                "/dg1/gp_estimate",
                "/dg1/reference",
                "/dg1/controller_status",
                "/dg1/plant_truth",
            )
        }
        clock = node.create_publisher(Clock, "/clock", qos.CLOCK)
        start = node.create_publisher(String, "/plant/start", qos.LATCHED)
        done = node.create_publisher(DiagnosticStatus, "/plant/done", qos.LATCHED)
        diag = node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        ex = make_executor(ctx)
        ex.add_node(node)
        rng = np.random.default_rng(7)
        bad = [math.nan, math.inf, -math.inf, 1e300, -1e6]
        layouts = [
            signals.MEASUREMENT_CHANNELS,
            signals.COMMAND_CHANNELS,
            ["v_d", "v_q"],
            ["k[0]", "x[0,0]"],
            ["step[0]", "missed[0]"],
        ]
        try:
            i, next_t = 0, time.monotonic()
            while not self.stop.is_set():
                next_t += self.period
                ex.spin_once(timeout_sec=max(0.0, next_t - time.monotonic()))
                frame = f"{run.get('id', 'x')}/dg1/dq" if i % 2 else "dg1/dq"
                for pub in js.values():
                    names = layouts[i % len(layouts)]
                    values = [bad[(i + j) % len(bad)] for j in range(len(names))]
                    m = JointState(name=names, position=values)
                    m.header.frame_id = frame
                    if i % 7 == 0:  # a step the nodes could take, a value they cannot
                        m.position = [float(rng.integers(0, 400))] + values[1:]
                    pub.publish(m)
                clock.publish(Clock(clock=Time(sec=-1 - i % 5)))
                if i % 50 == 0:
                    start.publish(String(data="not-the-run"))
                    kv = [
                        KeyValue(key="steps", value="0"),
                        KeyValue(key="run_id", value=run.get("id", "")),
                    ]
                    done.publish(DiagnosticStatus(name="/plant_sim", values=kv))
                    diag.publish(
                        DiagnosticArray(
                            status=[
                                DiagnosticStatus(
                                    name="/plant_sim", values=[KeyValue(key="ready", value="true")]
                                )
                            ]
                        )
                    )
                self.sent += len(js) + 1
                i += 1
        finally:
            ex.shutdown()
            node.destroy_node()
            ctx.try_shutdown()

    def close(self):
        self.stop.set()
        self.thread.join(timeout=20)


def test_garbage_on_every_input_at_a_high_rate_changes_nothing(ros_domain, tmp_path):
    """NaN, Inf, huge and malformed messages on every input topic of every node (and of
    the orchestrator), 500 a second on each, during a whole run: exit 0, the THD of
    the run without them (to the bit: a fortiori within 0.1 point), no constraint
    violation, every command finite, no process left. 800 steps: the 200 of ros-short
    can be over (~0.2 s now that no node searches its K) before the flooder's publishers
    have matched every node's subscriptions."""
    path = with_duration(DATA / "ros-short.yaml", 0.2, tmp_path)
    ref = _reference_summary(path, "lrmpc")
    flooder = Flooder(ros_domain)
    out = tmp_path / "out"
    launch = Launch(_args(path, "lrmpc", out, ros_domain), ros_env(ros_domain))
    try:
        rc = launch.wait()
    finally:
        flooder.close()
        launch.kill()
    assert rc == 0, "".join(launch.lines[-30:])
    assert flooder.sent > 2000
    s = json.loads((out / "summary.json").read_text())
    d, r = s["dgs"]["dg1"], ref["dgs"]["dg1"]
    assert s["status"] == "ok" and s["steps"] == ref["steps"]
    assert abs(d["thd_percent"] - r["thd_percent"]) <= 0.1
    assert d["thd_percent"] == r["thd_percent"]  # in fact unchanged
    assert d["constraint_violations"] == 0 and d["missed_steps"] == 0
    rec = RunRecord.load(out / "run.npz")
    assert np.isfinite(rec.dgs["dg1"]["u"]).all()
    nodes = s["ros"]["nodes"]
    lrmpc = nodes["/dg1/lrmpc"]
    assert int(lrmpc["bad_messages"]) > 0 and int(lrmpc["foreign_messages"]) > 0
    assert int(lrmpc.get("callback_errors", 0)) == 0
    assert s["ros"]["refused_messages"]["foreign"] + s["ros"]["refused_messages"]["bad"] > 0
    assert wait_gone(launch.all_pids(), 10.0) == []


# ---- two runs on one domain ------------------------------------------------------------
def test_two_runs_on_one_domain_each_give_their_solo_result(ros_domain, tmp_path):
    """Two users (or CI jobs) on the same domain at the same time: each run takes only its
    own messages, and each summary is the one of the run alone."""
    path = DATA / "ros-short.yaml"
    ref = _reference_summary(path, "lrmpc")
    env = ros_env(ros_domain)
    a = Launch(_args(path, "lrmpc", tmp_path / "a", ros_domain), env)
    b = Launch(_args(path, "lrmpc", tmp_path / "b", ros_domain), env)
    try:
        codes = [a.wait(), b.wait()]
    finally:
        a.kill()
        b.kill()
    assert codes == [0, 0], "".join(a.lines[-20:] + b.lines[-20:])
    ids = set()
    for run in ("a", "b"):
        s = json.loads((tmp_path / run / "summary.json").read_text())
        assert s["status"] == "ok" and s["steps"] == ref["steps"]
        for key in ("thd_percent", "v_d_rms_error", "v_q_rms_error", "constraint_violations"):
            assert s["dgs"]["dg1"][key] == ref["dgs"]["dg1"][key], (run, key)
        ids.add(s["ros"]["run_id"])
    assert len(ids) == 2
    assert wait_gone(a.all_pids() + b.all_pids(), 10.0) == []


# ---- SIGTERM ---------------------------------------------------------------------------
def test_sigterm_leaves_an_interrupted_summary_of_the_steps_done(ros_domain, tmp_path):
    """systemd, docker stop and CI timeouts send SIGTERM: the launcher stops its nodes,
    writes summary.json with status interrupted and the steps done (THD null with the
    reason: its window was not reached), and exits 143."""
    out = tmp_path / "out"
    # 2 s simulated (8000 steps): still running 1 s after the start, also with the pi loop
    # at ~0.3 ms a step (the shipped 800 steps can end before the signal)
    long_run = with_duration(config_dir() / "scenarios" / "single-dg-harmonic.yaml", 2.0, tmp_path)
    launch = Launch(
        _args(long_run, "pi", out, ros_domain),
        ros_env(ros_domain),
    )
    try:
        plant_log = out / "logs" / "plant_sim.log"
        _wait_for(
            lambda: "run started" in (plant_log.read_text() if plant_log.exists() else ""),
            120,
            "the run did not start",
        )
        time.sleep(1.0)  # mid-run
        launch.proc.send_signal(signal.SIGTERM)
        rc = launch.wait(60)
    finally:
        launch.kill()
    # the launcher's last lines say why if not (seen once under a loaded full suite: exit 1)
    assert rc == 143, "".join(launch.lines[-40:])
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and "SIGTERM" in s["failure"]["message"]
    assert 0 < s["steps"] < 8000
    d = s["dgs"]["dg1"]
    if s["steps"] < 0.2 / 250e-6:  # the THD window of single-dg-harmonic is [0.1, 0.2] s
        assert d["thd_percent"] is None and "before the end of the THD window" in d["thd_reason"]
    assert d["v_d_rms_error"] is None or math.isfinite(d["v_d_rms_error"])
    assert wait_gone(launch.all_pids(), 10.0) == []


# ---- a remote DG that disappears -------------------------------------------------------
def test_a_remote_dg_that_disappears_fails_the_run_naming_it(ros_domain, tmp_path):
    """--external-dgs dg2: dg2's nodes run under another launcher (--only-dg dg2, which
    learns the run id the orchestrator announces). When that launcher is killed (its nodes
    go with it), the orchestrator fails the run within its heartbeat timeout, naming dg2."""
    from lrmpc_ros.apps.orchestrator.planning import RosOptions
    from lrmpc_ros.apps.orchestrator.ros_mode import run_ros

    # 1 s simulated: still running when the remote is killed 0.5 s after the start, also
    # with the pi loop at ~0.3 ms a step (the 0.05 s of ros-two-dg.yaml can end before)
    path = with_duration(DATA / "ros-two-dg.yaml", 1.0, tmp_path)
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, "pi")
    remote = Launch(
        ["--scenario", str(path), "--controller", "pi", "--domain-id", str(ros_domain)]
        + ["--only-dg", "dg2", "--out", str(tmp_path / "remote")],
        ros_env(ros_domain),
    )

    def kill_remote_soon(_procs):
        threading.Timer(0.5, remote.proc.send_signal, (signal.SIGKILL,)).start()

    try:
        t0 = time.monotonic()
        res = run_ros(
            sc,
            str(path),
            "pi",
            0,
            settings,
            RosOptions(
                domain_id=ros_domain,
                progress=False,
                external_dgs=("dg2",),
                heartbeat_timeout_s=3.0,
                log_dir=tmp_path / "main",
            ),
            on_started=kill_remote_soon,
        )
        elapsed = time.monotonic() - t0
        remote.wait(30)
    finally:
        remote.kill()
    assert res.status == "failed", res.message
    assert res.message.startswith("DG dg2: its node /dg2/") and "gone" in res.message
    assert res.failed_node.startswith("/dg2/")
    assert elapsed < 60
    assert any("in run " + res.run_id in line for line in remote.lines), remote.lines
    assert wait_gone(remote.all_pids() + res.pids, 10.0) == []


# ---- the sockets of a run --------------------------------------------------------------
def udp_sockets(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every UDP socket the process holds (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table in ("udp", "udp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            addr, port = fields[1].split(":")
            if table == "udp":
                host = socket.inet_ntoa(struct.pack("<I", int(addr, 16)))
            else:
                host = str(ipaddress.IPv6Address(bytes.fromhex(addr)[::-1]))  # rough, rare
            out.append((host, int(port, 16)))
    return out


def test_a_default_run_binds_only_loopback(ros_domain, tmp_path):
    """During a run every UDP socket of every process of the run (launcher and nodes) is
    bound to 127.0.0.1, but for the sockets joined to the discovery multicast group
    (bound to the group address itself); ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone
    bound 0.0.0.0 and the host's address."""
    out = tmp_path / "out"
    launch = Launch(_args("single-dg-harmonic", "pi", out, ros_domain), ros_env(ros_domain))
    seen: dict[int, list] = {}
    try:
        plant_log = out / "logs" / "plant_sim.log"
        _wait_for(
            lambda: "run started" in (plant_log.read_text() if plant_log.exists() else ""),
            120,
            "the run did not start",
        )
        for pid in launch.all_pids():
            seen[pid] = udp_sockets(pid)
        launch.proc.send_signal(signal.SIGINT)
        launch.wait(60)
    finally:
        launch.kill()
    assert len(seen) == 4 and all(seen.values()), seen  # launcher, plant, GP, controller
    for pid, sockets in seen.items():
        for host, port in sockets:
            addr = ipaddress.ip_address(host)
            assert addr.is_loopback or addr.is_multicast, (pid, host, port)
    assert wait_gone(launch.all_pids(), 10.0) == []
