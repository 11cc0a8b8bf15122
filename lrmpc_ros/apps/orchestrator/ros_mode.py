"""``lrmpc-launch --mode ros``: every node its own process, the data collected over DDS.

    lrmpc-launch --scenario single-dg-harmonic --controller lrmpc            # ros is the default
    lrmpc-launch --mode ros --domain-id 42 --discovery localhost

Sequence: write one params file per node (a temp dir, removed at the end), start
plant_sim and per DG gp_estimator + lrmpc (network scenarios: + droop; the GP only for
lrmpc) (processes.py; ``external_dgs`` are left to ``run_dg`` on another machine), create
the recorder node, wait until every node reports on /diagnostics that its subscriptions
have matched publishers (and the recorder's have too), publish /plant/start, record
/<dg>/controller_status and /<dg>/plant_truth until /plant/done and every step has arrived,
stop the processes, and
build a RunRecord equal to the in-process one: the rows are the controller nodes' own
``controller_row`` output and the plant's truth (true state, abc waveforms, events)
comes over topics too, nothing through a shared filesystem. If a node dies, the run ends
with status "failed" naming it (exit code, last log lines).

Hooks: ``taps`` (see :class:`Tap`) get every recorded message, serialized, as it arrives:
the place for a rosbag2 writer (``--record``, not implemented here).
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lrmpc_ros.apps.orchestrator.inprocess import attach_network_log, attach_plant_log, run_meta
from lrmpc_ros.apps.orchestrator.processes import NodeLaunch, ProcessSet, child_env, cpu_seconds
from lrmpc_ros.apps.orchestrator.progress import Progress
from lrmpc_ros.apps.orchestrator.record import DGRecorder, RunRecord
from lrmpc_ros.common.status import STATUS_CODES

DEFAULT_DOMAIN_ID = 42
#: plant_truth fields that are boolean in the simulator's log (sent as 0.0 / 1.0)
BOOL_FIELDS = ("saturated", "violation")


class RunFailed(RuntimeError):
    """The run could not complete (a node died, start-up or progress timed out)."""


class Tap(Protocol):
    """Receives recorded traffic (e.g. a rosbag2 writer): topic, type name, CDR bytes and
    the receive time [ns, wall clock]. It gets the recorder's own topics (controller
    status, plant truth) plus the extra ``topics()`` it asks for, subscribed raw. The
    caller that made the tap closes it (after adding the run's timing, say)."""

    def topics(self) -> list[tuple[str, str]]: ...  # extra (topic, 'pkg/msg/Type') to subscribe

    def write(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None: ...

    def close(self) -> None: ...


@dataclass
class RosOptions:
    domain_id: int = DEFAULT_DOMAIN_ID
    discovery: str = "localhost"  # localhost | subnet
    plant_mode: str = "lockstep"  # lockstep | free
    real_time_factor: float = 0.1  # free mode
    plant_timeout_s: float = 5.0  # lockstep: command timeout
    estimate_timeout_s: float = 1.0  # lrmpc: wait for the GP estimate
    clock_every_steps: int = 4  # /clock at 1 kHz of simulated time
    truth_every_steps: int = 10  # steps per plant_truth block
    startup_timeout_s: float = 120.0  # all nodes up and matched
    stall_timeout_s: float = 60.0  # no step recorded for this long -> failed
    drain_timeout_s: float = 10.0  # after /plant/done, wait for the last rows
    log_dir: Path | None = None  # node logs (default: the temp dir, removed)
    progress: bool = True
    taps: list = field(default_factory=list)
    #: DGs whose nodes run elsewhere (another machine: ``lrmpc-launch --only-dg``); the
    #: orchestrator does not start them but waits for them like for its own
    external_dgs: tuple[str, ...] = ()


@dataclass
class RosRunResult:
    record: RunRecord | None
    timing: dict[str, float]
    status: str  # ok | failed | interrupted
    message: str = ""
    failed_node: str | None = None
    pids: list[int] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    ros: dict[str, Any] = field(default_factory=dict)  # node counters, missed steps, ...
    cpu_s: dict[str, float | None] = field(default_factory=dict)  # CPU time during the run
    tmp_dir: str = ""  # params files (removed at the end)


# ------------------------------------------------------------------------------------
# which nodes, with which parameters
# ------------------------------------------------------------------------------------
def scenario_param(scenario_arg: str | os.PathLike) -> str:
    """What the plant node gets as ``scenario``: an absolute path for a file, else the name."""
    p = Path(scenario_arg)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return str(p.resolve())
    return str(scenario_arg)


def plan_nodes(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    opt: RosOptions,
) -> list[NodeLaunch]:
    nodes = [
        NodeLaunch(
            name="/plant_sim",
            executable="plant_sim",
            module="plant_sim_node.node",
            node_name="plant_sim",
            params={
                "scenario": scenario_param(scenario_arg),
                "seed": int(seed),
                "mode": opt.plant_mode,
                "timeout_s": float(opt.plant_timeout_s),
                "real_time_factor": float(opt.real_time_factor),
                "autostart": False,
                "clock_every_steps": int(opt.clock_every_steps),
                "truth_every_steps": int(opt.truth_every_steps),
                "use_sim_time": False,
            },
        )
    ]
    network = is_network(scenario)
    for dg in scenario.dg_names:
        spec = scenario.dgs[dg]
        s = settings.get(dg, {})
        # a network run uses the GP only with lrmpc, as run_inprocess_network
        use_gp = not network or controller == "lrmpc"
        gp = dict(s.get("gp_estimator", {}))
        gp.update({"T_s": float(spec.nominal.T_s), "use_sim_time": True})
        ctl = dict(s.get("lrmpc", {}))
        ctl.update(
            {
                "controller": controller,
                "reference.v_d": float(spec.v_ref[0]),
                "reference.v_q": float(spec.v_ref[1]),
                "estimate_timeout_s": float(opt.estimate_timeout_s),
                "use_sim_time": True,
            }
        )
        if network:
            ctl.update({"wait_for_reference": True, "wait_for_estimate": use_gp})
        ctl.update({f"model.{k}": float(v) for k, v in spec.nominal.to_dict().items()})
        if network:
            nodes.append(
                NodeLaunch(
                    name=f"/{dg}/droop",
                    executable="droop",
                    module="droop_node.node",
                    namespace=f"/{dg}",
                    params={**droop_params(scenario, dg), "use_sim_time": True},
                )
            )
        if use_gp:
            nodes.append(
                NodeLaunch(
                    name=f"/{dg}/gp_estimator",
                    executable="gp_estimator",
                    module="lrmpc_ros.nodes.gp_node",
                    namespace=f"/{dg}",
                    params=gp,
                )
            )
        nodes.append(
            NodeLaunch(
                name=f"/{dg}/lrmpc",
                executable="lrmpc",
                module="lrmpc_ros.nodes.lrmpc_node",
                namespace=f"/{dg}",
                params=ctl,
            )
        )
    return nodes


def is_network(scenario) -> bool:
    return getattr(scenario, "network", None) is not None


def droop_config_of(scenario, dg: str):
    """The DroopConfig run_inprocess_network builds for ``dg`` (config/droop.yaml < scenario)."""
    from droop_node.config import droop_config

    return droop_config(dg, scenario.dgs[dg].nominal, None, scenario.dgs[dg].droop)


def droop_params(scenario, dg: str) -> dict[str, Any]:
    """The droop node's parameters: every field of that DroopConfig (resolved)."""
    from dataclasses import fields

    cfg = droop_config_of(scenario, dg)
    return {
        f.name: (
            getattr(cfg, f.name)
            if isinstance(getattr(cfg, f.name), str)
            else float(getattr(cfg, f.name))
        )
        for f in fields(cfg)
    }


# ------------------------------------------------------------------------------------
# the plant's truth, rebuilt from /<dg>/plant_truth (what attach_plant_log reads)
# ------------------------------------------------------------------------------------
class RemoteLog:
    """The parts of SimulationLog a RunRecord needs, assembled from plant_truth messages."""

    def __init__(
        self,
        dgs,
        per_step: dict[str, dict[str, np.ndarray]],
        t_fine: np.ndarray,
        fine: dict[str, dict[str, np.ndarray]],
        events: list[tuple[float, str]],
    ):
        self.dg_names = tuple(dgs)
        self._per_step = per_step  # name -> dg -> (K, ...)
        self.t_fine = t_fine
        self._fine = fine  # name -> dg -> (3, n)
        self.events = events

    def __getattr__(self, name: str):
        d = self.__dict__
        if name in d.get("_per_step", {}):
            return d["_per_step"][name]
        if name in d.get("_fine", {}):
            return d["_fine"][name]
        if name == "x_true" and "x" in d.get("_per_step", {}):
            return d["_per_step"]["x"]
        raise AttributeError(name)


class RemotePlant:
    """Stands in for the MicrogridSimulator in attach_plant_log (``dg_names``, ``log``) and,
    for a network run, attach_network_log (``bus_names``; the log's per-bus series)."""

    def __init__(self, log: RemoteLog, bus_names=()):
        self.log = log
        self.dg_names = log.dg_names
        self.bus_names = tuple(bus_names)


# ------------------------------------------------------------------------------------
# the recorder node
# ------------------------------------------------------------------------------------
def make_collector(dgs, n_steps: int, context=None, taps=(), bus_truth: bool = False):
    """The orchestrator's node (built lazily: rclpy only imported in ROS mode)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from lrmpc_ros.common import codec, topics
    from lrmpc_ros.ros_common import qos

    class RunCollector(Node):
        def __init__(self):
            super().__init__("lrmpc_orchestrator", context=context)
            self.dgs = tuple(dgs)
            self.n_steps = n_steps
            self.status_msgs = {dg: {} for dg in self.dgs}
            self.truth_msgs = {dg: {} for dg in self.dgs}  # first step of a block -> msg
            self.truth_steps = dict.fromkeys(self.dgs, 0)
            self.status_steps = dict.fromkeys(self.dgs, 0)
            self.bus_msgs: dict[int, Any] = {}
            self.bus_steps = 0
            self.bus_truth = bus_truth
            self.done: DiagnosticStatus | None = None
            self.diag: dict[str, dict[str, str]] = {}
            self.ready: dict[str, bool] = {}
            self.taps = list(taps)
            self.subs = []
            for dg in self.dgs:
                self.subs.append(
                    self.create_subscription(
                        JointState,
                        topics.dg_topic(dg, topics.STATUS),
                        lambda msg, dg=dg: self._store_status(dg, msg),
                        qos.RECORD,
                    )
                )
                self.subs.append(
                    self.create_subscription(
                        JointState,
                        topics.dg_topic(dg, topics.TRUTH),
                        lambda msg, dg=dg: self._store_truth(dg, msg),
                        qos.RECORD,
                    )
                )
            if bus_truth:
                self.subs.append(
                    self.create_subscription(
                        JointState, topics.BUS_TRUTH, self._store_bus, qos.RECORD
                    )
                )
            self.subs.append(
                self.create_subscription(DiagnosticStatus, topics.DONE, self._on_done, qos.LATCHED)
            )
            self.create_subscription(
                DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.DIAGNOSTICS
            )
            self.pub_start = self.create_publisher(Empty, topics.START, qos.LATCHED)
            for tap in self.taps:  # extra topics a tap wants, raw (serialized) as they come
                for topic, msgtype in tap.topics():
                    self.create_subscription(
                        _msg_class(msgtype),
                        topic,
                        lambda data, topic=topic, msgtype=msgtype, tap=tap: tap.write(
                            topic, msgtype, data, time.time_ns()
                        ),
                        qos_for(topic),
                        raw=True,
                    )
            self._serialize = serialize_message

        def _store_truth(self, dg: str, msg) -> None:
            self.truth_steps[dg] += codec.block_length(msg.name)
            self.truth_msgs[dg][int(msg.position[0])] = msg
            if self.taps:
                self._tap(topics.dg_topic(dg, topics.TRUTH), msg)

        def _store_bus(self, msg) -> None:
            self.bus_steps += codec.block_length(msg.name)
            self.bus_msgs[int(msg.position[0])] = msg
            if self.taps:
                self._tap(topics.BUS_TRUTH, msg)

        def _store_status(self, dg: str, msg) -> None:
            self.status_steps[dg] += codec.block_length(msg.name)
            self.status_msgs[dg][int(msg.position[0])] = msg
            if self.taps:
                self._tap(topics.dg_topic(dg, topics.STATUS), msg)

        def _tap(self, topic: str, msg) -> None:
            data = self._serialize(msg)
            t_ns = time.time_ns()  # receive time, like ros2 bag record
            for tap in self.taps:
                tap.write(topic, "sensor_msgs/msg/JointState", data, t_ns)

        def _on_done(self, msg) -> None:
            self.done = msg
            if self.taps:  # from this (matched, latched) reader: a late raw reader can miss it
                data = self._serialize(msg)
                for tap in self.taps:
                    tap.write(
                        topics.DONE, "diagnostic_msgs/msg/DiagnosticStatus", data, time.time_ns()
                    )

        def _on_diag(self, msg) -> None:
            for st in msg.status:
                vals = {kv.key: kv.value for kv in st.values}
                vals["_message"] = st.message
                self.diag[st.name] = vals
                self.ready[st.name] = vals.get("ready") == "true"

        def matched(self) -> bool:
            return all(s.get_publisher_count() >= 1 for s in self.subs)

        def steps_recorded(self) -> int:
            n = (
                min(min(self.status_steps[dg], self.truth_steps[dg]) for dg in self.dgs)
                if self.dgs
                else 0
            )
            return min(n, self.bus_steps) if self.bus_truth else n

        def complete(self) -> bool:
            return self.done is not None and self.steps_recorded() >= self.done_steps()

        def done_steps(self) -> int:
            if self.done is None:
                return self.n_steps
            vals = {kv.key: kv.value for kv in self.done.values}
            return int(vals.get("steps", self.n_steps))

        def start(self) -> None:
            self.pub_start.publish(Empty())

    return RunCollector()


def _msg_class(msgtype: str):
    """'sensor_msgs/msg/JointState' -> the message class."""
    import importlib

    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def qos_for(topic: str):
    """The QoS this project publishes ``topic`` with (to subscribe compatibly)."""
    from lrmpc_ros.common import topics
    from lrmpc_ros.ros_common import qos

    if topic == topics.CLOCK:
        return qos.CLOCK
    if topic == topics.DIAGNOSTICS:
        return qos.DIAGNOSTICS
    if topic in (topics.START, topics.DONE):
        return qos.LATCHED
    if topic.endswith("/" + topics.REFERENCE):
        return qos.REFERENCE
    if topic.endswith(("/" + topics.MEASUREMENT, "/" + topics.COMMAND, "/" + topics.ESTIMATE)):
        return qos.LOCKSTEP
    return qos.RECORD


def done_values(done) -> dict[str, str]:
    return {kv.key: kv.value for kv in done.values} if done is not None else {}


def build_record(collector, scenario, controller: str, seed: int) -> tuple[RunRecord, dict]:
    """RunRecord from the recorded messages (rows as controller_row built them)."""
    from lrmpc_ros.common import codec
    from lrmpc_ros.ros_common import wire

    row_codec = codec.RowCodec()
    dgs = collector.dgs
    done = done_values(collector.done)
    # per-step truth rows, unpacked from the blocks; steps covered contiguously from 0
    n = collector.n_steps
    truth_rows = {}
    for dg in dgs:
        rows = [
            r
            for _, msg in sorted(collector.truth_msgs[dg].items())
            for r in codec.unstack_rows(row_codec.decode(msg.name, wire.values_of(msg)))
        ]
        m = 0
        while m < len(rows) and int(rows[m]["step"]) == m:
            m += 1
        truth_rows[dg] = rows[:m]
        n = min(n, m)
    recorders = {}
    per_step: dict[str, dict[str, np.ndarray]] = {}
    fine: dict[str, dict[str, np.ndarray]] = {}
    t_fine = np.zeros(0)
    missing_rows = {}
    for dg in dgs:
        truth = truth_rows[dg][:n]
        rec = DGRecorder()
        template = None
        missing = 0
        status = {}
        for _, msg in sorted(collector.status_msgs[dg].items()):
            for r in codec.unstack_rows(row_codec.decode(msg.name, wire.values_of(msg))):
                status[int(r["k"])] = r
        for k in range(n):
            row = status.get(k)
            if row is not None:
                template = template or row
            if row is None:
                missing += 1
                row = _placeholder(template, k, truth[k])
            for key in [key for key in row if key.startswith("ros.")]:
                del row[key]
            row["missed"] = float(truth[k]["missed"])
            rec.add(**row)
        recorders[dg] = rec
        missing_rows[dg] = missing
        for key in truth[0] if truth else ():
            if key in ("step", "t", "missed", "t_fine") or key.endswith("_abc"):
                continue
            a = np.array([r[key] for r in truth])
            per_step.setdefault(key, {})[dg] = a.astype(bool) if key in BOOL_FIELDS else a
        for key in ("v_abc", "i_o_abc"):
            if truth and key in truth[0]:
                fine.setdefault(key, {})[dg] = np.concatenate([r[key] for r in truth], axis=1)
        if truth:
            t_fine = np.concatenate([r["t_fine"] for r in truth])
    events = []
    j = 0
    while f"event.{j}.t" in done:
        events.append((float(done[f"event.{j}.t"]), done[f"event.{j}.text"]))
        j += 1
    meta = run_meta(scenario, controller, "ros", seed)
    bus_names: list[str] = []
    log = RemoteLog(dgs, per_step, t_fine, fine, events)
    if is_network(scenario):
        meta["droop"] = {dg: droop_config_of(scenario, dg).as_dict() for dg in dgs}
        bus_names = _attach_bus_truth(log, collector, row_codec, n)
        meta["network"] = {"dgs": list(dgs), "buses": bus_names}
    rec = RunRecord(meta=meta, dgs={dg: recorders[dg].freeze() for dg in dgs})
    if n:
        plant = RemotePlant(log, bus_names)
        attach_plant_log(rec, plant)
        if is_network(scenario):
            attach_network_log(rec, plant)
    else:
        rec.events = events
    info = {"rows_missing": missing_rows, "steps_recorded": n}
    return rec, info


def _attach_bus_truth(log: RemoteLog, collector, row_codec, n: int) -> list[str]:
    """Per-bus series of the first n steps from /plant/bus_truth onto ``log`` (the
    attributes attach_network_log reads); returns the bus names in the plant's order."""
    from lrmpc_ros.common import codec
    from lrmpc_ros.ros_common import wire

    rows = [
        r
        for _, msg in sorted(collector.bus_msgs.items())
        for r in codec.unstack_rows(row_codec.decode(msg.name, wire.values_of(msg)))
    ][:n]
    names = [key[: -len(".v_dq")] for key in (rows[0] if rows else {}) if key.endswith(".v_dq")]
    log.t = np.array([r["t"] for r in rows], dtype=float)
    log.bus_v_dq = {b: np.array([r[f"{b}.v_dq"] for r in rows]).reshape(-1, 2) for b in names}
    log.bus_voltage = {b: np.hypot(v[:, 0], v[:, 1]) for b, v in log.bus_v_dq.items()}
    log.bus_frequency = {b: np.array([r[f"{b}.f_hz"] for r in rows], dtype=float) for b in names}
    log.bus_v_abc = {
        b: (np.concatenate([r[f"{b}.v_abc"] for r in rows], axis=1) if rows else np.zeros((3, 0)))
        for b in names
    }
    return names


def _flag_summary(flags: dict[str, np.ndarray]) -> dict[str, Any]:
    """Per-step node flags: counts (sums), timings (``*_us``: median, p99, mean)."""
    out: dict[str, Any] = {}
    for k, v in flags.items():
        a = v[np.isfinite(v)]
        if k.endswith("_us"):
            out[k] = (
                {
                    "median": float(np.median(a)),
                    "p99": float(np.percentile(a, 99)),
                    "mean": float(np.mean(a)),
                }
                if a.size
                else None
            )
        else:
            out[k] = int(np.sum(a))
    return out


def _placeholder(template: dict | None, k: int, truth: dict) -> dict:
    """A row for a step whose controller status never arrived (status 'missed')."""
    if template is None:
        return {"k": float(k), "t": float(truth["t"]), "status": float(STATUS_CODES["missed"])}
    row = {}
    for key, v in template.items():
        row[key] = np.full_like(v, math.nan) if isinstance(v, np.ndarray) else math.nan
    row.update(k=float(k), t=float(truth["t"]), status=float(STATUS_CODES["missed"]))
    if "u" in row and "u_applied" in truth:
        row["u"] = np.array(truth["u_applied"], dtype=float)
    return row


# ------------------------------------------------------------------------------------
# the run
# ------------------------------------------------------------------------------------
def run_ros(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    opt: RosOptions | None = None,
    on_started=None,
) -> RosRunResult:
    """Run ``scenario`` with one process per node; see the module docstring.

    ``on_started(processes)`` is called once the run has started (tests use it to kill a
    node mid-run).
    """
    opt = opt or RosOptions()
    remove_stale_tmp_dirs()
    tmp = Path(tempfile.mkdtemp(prefix=f"lrmpc-ros-{os.getpid()}-"))
    log_dir = Path(opt.log_dir) if opt.log_dir else tmp / "logs"
    env = child_env(opt.domain_id, opt.discovery)
    planned = plan_nodes(scenario, scenario_arg, controller, seed, settings, opt)
    expected = [n.name for n in planned]
    external = set(opt.external_dgs)
    unknown = sorted(external - set(scenario.dg_names))
    if unknown:
        return RosRunResult(
            record=None,
            timing={},
            status="failed",
            message=f"--external-dgs: unknown DG(s) {unknown}; the scenario "
            f"has {list(scenario.dg_names)}",
        )
    nodes = [n for n in planned if n.namespace.strip("/") not in external]
    result = RosRunResult(record=None, timing={}, status="failed", tmp_dir=str(tmp))
    t_launch = time.perf_counter()
    saved_env = {
        k: os.environ.get(k)
        for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")
    }
    collector = ctx = executor = None
    procs = ProcessSet(env, tmp / "params", log_dir)
    try:
        with procs:
            for n in nodes:  # before our own DDS participant exists: fork without threads
                r = procs.start(n)
                print(f"  started {n.name} (pid {r.pid})", file=sys.stderr, flush=True)
            result.pids = procs.pids()
            import rclpy
            from rclpy.context import Context

            from lrmpc_ros.ros_common.node import make_executor

            for k in saved_env:
                if k in env:
                    os.environ[k] = env[k]
            ctx = Context()
            rclpy.init(context=ctx, domain_id=int(opt.domain_id))
            collector = make_collector(
                scenario.dg_names, scenario.n_steps, ctx, opt.taps, bus_truth=is_network(scenario)
            )
            executor = make_executor(ctx)
            executor.add_node(collector)

            def check_alive(phase: str) -> None:
                dead = procs.dead()
                if dead:
                    r = dead[0]
                    result.failed_node = r.launch.name
                    raise RunFailed(
                        f"node {r.launch.name} (pid {r.pid}) exited with code "
                        f"{r.proc.returncode} {phase}; last output:\n{r.tail()}"
                    )

            # ---- discovery: every node up, its subscriptions matched, ours too
            deadline = time.monotonic() + opt.startup_timeout_s
            while True:
                executor.spin_once(timeout_sec=0.05)
                check_alive("during start-up")
                not_ready = [n for n in expected if not collector.ready.get(n)]
                if not not_ready and collector.matched():
                    break
                if time.monotonic() > deadline:
                    detail = (
                        ", ".join(
                            f"{n}: {collector.diag.get(n, {}).get('_message', 'not seen')}"
                            for n in not_ready
                        )
                        or "recorder subscriptions not matched"
                    )
                    raise RunFailed(
                        f"start-up timed out after {opt.startup_timeout_s} s ({detail})"
                    )
            startup_s = time.perf_counter() - t_launch
            cpu_start = {r.launch.name: cpu_seconds(r.pid) for r in procs.procs}
            cpu_start["orchestrator"] = time.process_time()
            collector.start()
            t0 = time.perf_counter()
            if on_started is not None:
                on_started(procs)
            bar = Progress(scenario.n_steps, scenario.T_s, enabled=opt.progress)
            last_n, last_change = -1, time.monotonic()
            done_at = None
            while not collector.complete():
                executor.spin_once(timeout_sec=0.05)
                check_alive(f"at t_sim = {collector.steps_recorded() * scenario.T_s * 1e3:.2f} ms")
                n_rec = collector.steps_recorded()
                bar.update(n_rec)
                now = time.monotonic()
                if n_rec != last_n:
                    last_n, last_change = n_rec, now
                elif now - last_change > opt.stall_timeout_s:
                    raise RunFailed(f"no progress for {opt.stall_timeout_s} s at step {n_rec}")
                if collector.done is not None:
                    done_at = done_at or now
                    if now - done_at > opt.drain_timeout_s:
                        raise RunFailed(
                            f"plant done but only {n_rec} of "
                            f"{collector.done_steps()} steps recorded"
                        )
            bar.close(collector.steps_recorded())
            wall = time.perf_counter() - t0
            cpu_end = {r.launch.name: cpu_seconds(r.pid) for r in procs.procs}
            cpu_end["orchestrator"] = time.process_time()
            result.cpu_s = {
                k: (v - cpu_start[k]) if v is not None and cpu_start.get(k) is not None else None
                for k, v in cpu_end.items()
            }
            result.timing = {"wall_time_s": wall, "startup_s": startup_s}
            result.status = "ok"
    except RunFailed as exc:
        result.status, result.message = "failed", str(exc)
    except KeyboardInterrupt:
        result.status, result.message = "interrupted", "interrupted (Ctrl-C)"
    finally:
        result.exit_codes = {r.launch.name: r.proc.returncode for r in procs.procs}
        if collector is not None:
            info = None
            try:
                result.record, info = build_record(collector, scenario, controller, seed)
            except Exception as exc:  # noqa: BLE001 - a partial record must not hide the cause
                if result.status == "ok":
                    result.status = "failed"
                    result.message = f"could not build the record: {type(exc).__name__}: {exc}"
            result.ros = _ros_info(collector, info)
        if executor is not None:
            executor.shutdown()
        if collector is not None:
            collector.destroy_node()
        if ctx is not None:
            ctx.try_shutdown()
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if result.status != "ok" and opt.log_dir is None:
            _keep_logs(tmp, result)
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def run_dg(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    dg: str,
    opt: RosOptions | None = None,
    linger_s: float = 2.0,
) -> int:
    """``lrmpc-launch --only-dg DG``: start the nodes of one DG only (the same nodes and
    parameters the orchestrator would start for it), for a run whose orchestrator was told
    ``--external-dgs DG``; stop them ``linger_s`` after /plant/done (so their last status
    rows reach the recorder), or when one dies or on Ctrl-C. Returns the exit code."""
    opt = opt or RosOptions()
    if dg not in scenario.dg_names:
        print(
            f"lrmpc-launch: --only-dg: unknown DG {dg!r}; the scenario has "
            f"{list(scenario.dg_names)}",
            file=sys.stderr,
        )
        return 2
    nodes = [
        n
        for n in plan_nodes(scenario, scenario_arg, controller, seed, settings, opt)
        if n.namespace.strip("/") == dg
    ]
    tmp = Path(tempfile.mkdtemp(prefix=f"lrmpc-ros-{os.getpid()}-"))
    log_dir = Path(opt.log_dir) if opt.log_dir else tmp / "logs"
    env = child_env(opt.domain_id, opt.discovery)
    procs = ProcessSet(env, tmp / "params", log_dir)
    ctx = node = executor = None
    code = 1
    try:
        with procs:
            for n in nodes:  # before our own participant exists (fork without threads)
                r = procs.start(n)
                print(f"  started {n.name} (pid {r.pid})", file=sys.stderr, flush=True)
            import rclpy
            from diagnostic_msgs.msg import DiagnosticStatus
            from rclpy.context import Context
            from rclpy.node import Node

            from lrmpc_ros.common import topics
            from lrmpc_ros.ros_common import qos
            from lrmpc_ros.ros_common.node import make_executor

            for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
                os.environ[k] = env[k]
            ctx = Context()
            rclpy.init(context=ctx, domain_id=int(opt.domain_id))
            node = Node(f"lrmpc_launch_{dg}", context=ctx)
            executor = make_executor(ctx)
            executor.add_node(node)
            done = []
            node.create_subscription(DiagnosticStatus, topics.DONE, done.append, qos.LATCHED)
            print(
                f"lrmpc-launch: nodes of {dg} up; waiting for the run to end (/plant/done)",
                file=sys.stderr,
                flush=True,
            )
            done_at = None
            while True:
                executor.spin_once(timeout_sec=0.1)
                dead = procs.dead()
                if dead:
                    r = dead[0]
                    print(
                        f"lrmpc-launch: node {r.launch.name} (pid {r.pid}) exited with code "
                        f"{r.proc.returncode}; last output:\n{r.tail()}",
                        file=sys.stderr,
                    )
                    break
                if done and done_at is None:
                    done_at = time.monotonic()
                if done_at is not None and time.monotonic() - done_at >= linger_s:
                    code = 0
                    break
    except KeyboardInterrupt:
        code = 130
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if ctx is not None:
            ctx.try_shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    if code == 0:
        print(f"lrmpc-launch: run ended; nodes of {dg} stopped", file=sys.stderr)
    return code


def node_flags(collector) -> dict[str, dict[str, Any]]:
    """The ``ros.*`` channels of every controller status row, summarised per DG."""
    from lrmpc_ros.common import codec
    from lrmpc_ros.ros_common import wire

    row_codec = codec.RowCodec()
    out = {}
    for dg in collector.dgs:
        cols: dict[str, list[np.ndarray]] = {}
        for msg in collector.status_msgs[dg].values():
            for key, v in row_codec.decode(msg.name, wire.values_of(msg)).items():
                if key.startswith("ros."):
                    cols.setdefault(key[4:], []).append(np.atleast_1d(v))
        out[dg] = _flag_summary({k: np.concatenate(v) for k, v in cols.items()})
    return out


def remove_stale_tmp_dirs() -> None:
    """Params dirs of launchers that died without cleaning up (SIGKILL): their PID is gone."""
    import re

    from lrmpc_ros.apps.orchestrator.processes import alive

    for d in Path(tempfile.gettempdir()).glob("lrmpc-ros-*-*"):
        m = re.fullmatch(r"lrmpc-ros-(\d+)-\w+", d.name)
        if m and d.is_dir() and not alive(int(m.group(1))):
            shutil.rmtree(d, ignore_errors=True)


def _ros_info(collector, info: dict | None) -> dict[str, Any]:
    done = done_values(collector.done)
    out: dict[str, Any] = {"node_flags": node_flags(collector)}
    if info is not None:
        out.update(steps_recorded=info["steps_recorded"], status_rows_missing=info["rows_missing"])
    if done:
        out["plant"] = {k: v for k, v in done.items() if not k.startswith("event.")}
    out["nodes"] = {
        name: {k: v for k, v in d.items() if not k.startswith("_")}
        for name, d in sorted(collector.diag.items())
    }
    return out


def _keep_logs(tmp: Path, result: RosRunResult) -> None:
    """On failure, quote where the node logs went (copied out of the temp dir)."""
    dst = Path(tempfile.gettempdir()) / f"lrmpc-ros-logs-{os.getpid()}"
    try:
        if (tmp / "logs").is_dir():
            shutil.copytree(tmp / "logs", dst, dirs_exist_ok=True)
            result.message += f"\n(node logs: {dst})"
    except OSError:
        pass


def print_failure(result: RosRunResult) -> None:
    print(f"lrmpc-launch: run {result.status}: {result.message}", file=sys.stderr)


# ------------------------------------------------------------------------------------
# command line (lrmpc-launch --mode ros)
# ------------------------------------------------------------------------------------
def default_domain_id() -> int:
    try:
        return int(os.environ.get("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID))
    except ValueError:
        return DEFAULT_DOMAIN_ID


def add_ros_arguments(p) -> None:
    g = p.add_argument_group("ROS mode (--mode ros)")
    g.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help=f"ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID or {DEFAULT_DOMAIN_ID})",
    )
    g.add_argument(
        "--discovery",
        choices=("localhost", "subnet"),
        default="localhost",
        help="DDS discovery range of every node: localhost (default, nothing leaves "
        "this host) or subnet (opt-in: nodes on other machines of the subnet can "
        "join, e.g. to monitor)",
    )
    g.add_argument(
        "--plant-mode",
        choices=("lockstep", "free"),
        default="lockstep",
        help="lockstep (default, deterministic): the plant waits for every command; "
        "free: the plant runs on a wall timer at --real-time-factor",
    )
    g.add_argument(
        "--real-time-factor",
        type=float,
        default=0.1,
        help="free mode: simulated seconds per wall second",
    )
    g.add_argument(
        "--command-timeout",
        type=float,
        default=5.0,
        help="lockstep: seconds the plant waits for a step's commands before "
        "holding the previous ones (counted as missed steps)",
    )
    g.add_argument(
        "--estimate-timeout",
        type=float,
        default=1.0,
        help="seconds a controller waits for its GP estimate before computing without it (flagged)",
    )
    g.add_argument(
        "--startup-timeout",
        type=float,
        default=120.0,
        help="seconds to wait for every node to be up and matched",
    )
    g.add_argument(
        "--record",
        nargs="?",
        const="",
        default=None,
        metavar="BAG",
        help="also write a rosbag2 (MCAP, rosbags library) of every topic of the "
        "run, readable by ros2 bag, Foxglove, PlotJuggler and lrmpc-report "
        "(default path: OUT/bag)",
    )
    g.add_argument(
        "--external-dgs",
        default="",
        metavar="DG[,DG...]",
        help="DGs whose nodes run elsewhere (another machine, started there with "
        "--only-dg): not started here, but waited for; use --discovery subnet",
    )
    g.add_argument(
        "--only-dg",
        default=None,
        metavar="DG",
        help="start only the nodes of this DG (droop, gp_estimator, lrmpc) for a run "
        "whose orchestrator runs elsewhere with --external-dgs DG; they stop when "
        "the run ends",
    )
    g.add_argument(
        "--clock-every",
        type=int,
        default=4,
        help="publish /clock every N steps (default 4: 1 kHz of simulated time)",
    )


def options_from_args(args) -> RosOptions:
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise ValueError(f"--domain-id must be in 0..232, got {args.domain_id}")
    for name in ("real_time_factor", "command_timeout", "estimate_timeout", "startup_timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if args.clock_every < 1:
        raise ValueError(f"--clock-every must be >= 1, got {args.clock_every}")
    return RosOptions(
        domain_id=args.domain_id if args.domain_id is not None else default_domain_id(),
        discovery=args.discovery,
        plant_mode=args.plant_mode,
        real_time_factor=args.real_time_factor,
        plant_timeout_s=args.command_timeout,
        estimate_timeout_s=args.estimate_timeout,
        startup_timeout_s=args.startup_timeout,
        clock_every_steps=args.clock_every,
        progress=not args.quiet,
        external_dgs=tuple(d.strip() for d in args.external_dgs.split(",") if d.strip()),
    )


def failed_summary(result: RosRunResult, scenario, controller: str, seed: int) -> dict[str, Any]:
    """summary.json of a run that did not complete (whatever could be computed)."""
    from lrmpc_ros.apps.orchestrator.summary import summarize

    rec = result.record
    if rec is not None and rec.dgs and all(len(d.get("t", ())) for d in rec.dgs.values()):
        try:
            s = summarize(rec, status=result.status, **result.timing)
        except Exception:  # noqa: BLE001 - partial data: fall back to the header only
            s = None
        if s is not None:
            s["failure"] = {"message": result.message, "node": result.failed_node}
            return s
    meta = run_meta(scenario, controller, "ros", seed)
    return {
        "scenario": meta["scenario"],
        "controller": controller,
        "mode": "ros",
        "status": result.status,
        "seed": int(seed),
        "steps": 0,
        "sim_time_s": 0.0,
        "failure": {"message": result.message, "node": result.failed_node},
        "dgs": {},
    }


def main_ros(args, scenario, settings, out: Path, write_outputs, print_summary) -> int:
    """The ``ros`` branch of lrmpc-launch; returns the exit code."""
    import json

    from lrmpc_ros.apps.orchestrator.summary import summarize

    try:
        opt = options_from_args(args)
    except ValueError as exc:
        print(f"lrmpc-launch: {exc}", file=sys.stderr)
        return 2
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        print(
            f"lrmpc-launch: --mode ros needs ROS 2 (rclpy): {exc}; use --mode inprocess without it",
            file=sys.stderr,
        )
        return 2
    opt.log_dir = Path(out) / "logs"
    if args.only_dg:
        print(
            f"lrmpc-launch: nodes of {args.only_dg} only, domain {opt.domain_id}, discovery "
            f"{opt.discovery}; node logs in {opt.log_dir}/",
            file=sys.stderr,
        )
        return run_dg(
            scenario, args.scenario, args.controller, args.seed, settings, args.only_dg, opt
        )
    t0 = time.perf_counter()
    print(
        f"lrmpc-launch: ROS mode, domain {opt.domain_id}, discovery {opt.discovery}, "
        f"plant {opt.plant_mode}; node logs in {opt.log_dir}/",
        file=sys.stderr,
    )
    tap = None
    if getattr(args, "record", None) is not None:
        from lrmpc_ros.apps.monitor.record import BagTap

        bag = Path(args.record) if args.record else Path(out) / "bag"
        if bag.exists():
            print(f"lrmpc-launch: --record: {bag} exists; choose another path", file=sys.stderr)
            return 2
        bag.parent.mkdir(parents=True, exist_ok=True)
        tap = BagTap.for_run(bag, scenario, args.controller, args.seed)
        opt.taps = [tap]
    try:
        res = run_ros(scenario, args.scenario, args.controller, args.seed, settings, opt)
    finally:
        if tap is not None:  # close the bag whatever happened: nothing recorded is lost
            tap.set_run_meta(timing=getattr(locals().get("res"), "timing", {}))
            tap.close()
            print(f"  recording in {bag}", file=sys.stderr)
    if res.status == "ok" and res.record is not None:
        summary = summarize(res.record, status="ok", **res.timing)
        summary["ros"] = res.ros
        write_outputs(res.record, summary, out, with_figures=not args.no_figures)
        print_summary(summary)
        print(
            f"  results in {out}/ (summary.json, report.md, figures); "
            f"total {time.perf_counter() - t0:.1f} s"
        )
        return 0
    print_failure(res)
    summary = failed_summary(res, scenario, args.controller, args.seed)
    summary["ros"] = res.ros
    out.mkdir(parents=True, exist_ok=True)
    try:
        write_outputs(res.record, summary, out, with_figures=False)
    except Exception:  # noqa: BLE001 - at least summary.json must be there
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"  summary (status {res.status}) in {out}/summary.json", file=sys.stderr)
    return 130 if res.status == "interrupted" else 1
