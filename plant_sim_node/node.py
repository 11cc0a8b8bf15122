"""``plant_sim`` node: the microgrid simulator behind topics (a thin ROS adapter).

    plant_sim --ros-args -p scenario:=single-dg-harmonic -p mode:=lockstep

Per DG it publishes ``/<dg>/measurement`` (noisy sample of step k, stamped t_k) and
``/<dg>/plant_truth`` (per step the true state and the fine abc waveform of [t_k, t_k+1),
for recording and THD; sent in blocks of ``truth_every_steps``) and subscribes
``/<dg>/command``; it also publishes ``/clock``, ``/plant/bus_truth`` (network
scenarios) and, at the end, ``/plant/done`` (diagnostic_msgs/DiagnosticStatus, latched).

Lockstep (default): the plant advances from k to k+1 only when every DG's command for
step k has arrived, so results are deterministic and independent of wall-clock speed.
If a command is ``timeout_s`` late (steady clock) the previous applied command of that
DG is held, the step is counted as missed (``missed`` channel of plant_truth, and the
done message) and the run goes on: never a deadlock. Free-running: a steady wall timer
advances one step per T_s / real_time_factor, holding the previous command of any DG
whose command has not arrived yet. Which commands apply is decided by the ROS-free
:class:`plant_sim_node.lockstep.LockstepBarrier`; this node turns messages and timers
into its events and steps the simulator.

Inputs are untrusted: a command counts only if its frame names this run and its DG
(``<run_id>/<dg>/dq``), its layout is the command's, its step an integer and its values
finite and within the DG's bounds (:mod:`lrmpc_ros.common.inbound`); anything else is
counted (``bad_messages``, ``foreign_messages``, ``future_commands.<dg>``) and dropped.

Start: with ``autostart`` the run starts ``start_delay_s`` after every command
subscription has matched a publisher; otherwise (the orchestrator) on ``/plant/start``
(std_msgs/String: the run id). This node is the clock source, so it keeps use_sim_time
false.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from lrmpc_ros.common import codec, signals, topics
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.inbound import Rejected, expected_frame, run_frame
from lrmpc_ros.ros_common import qos, wire
from lrmpc_ros.ros_common.node import (
    attach_reports,
    count_rejected,
    guarded,
    run_node,
    steady_clock,
)
from lrmpc_ros.ros_common.params import (
    ParameterError,
    ParamSpec,
    declare,
    declared_run_id,
    run_id_spec,
)
from plant_sim_node.lockstep import LockstepBarrier
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator
from plant_sim_node.transforms import inv_park

MODES = ("lockstep", "free")
#: lockstep command timeout when changed at run time [s]: above any step's round trip
#: (~2 ms; 40 ms with a GP fit), so that a change from outside cannot make steps missed
COMMAND_TIMEOUT_MIN_S = 0.5
#: per-step fields of the simulator's log sent on plant_truth (those the log has)
TRUTH_FIELDS = ("x", "i_o", "u_cmd", "u_applied", "saturated", "violation")
#: network scenarios (rotating DG frames) add the true P, Q and the frame angle of each DG
GRID_TRUTH_FIELDS = ("p", "q", "delta")


def plant_specs() -> list[ParamSpec]:
    return [
        run_id_spec(),
        ParamSpec(
            "scenario",
            "single-dg-harmonic",
            "scenario name in config/scenarios or path to a scenario YAML",
            read_only=True,
        ),
        ParamSpec("seed", 0, "seed of the measurement noise", read_only=True, lo=0, hi=2**31 - 1),
        ParamSpec(
            "mode",
            "lockstep",
            "lockstep: wait for every DG's command; free: wall timer",
            read_only=True,
            choices=MODES,
        ),
        ParamSpec(
            "timeout_s",
            5.0,
            "lockstep: wall time to wait for the commands of a step "
            "before holding the previous ones (counted as missed)",
            "s",
            lo=1e-3,
            hi=3600.0,
            runtime_lo=COMMAND_TIMEOUT_MIN_S,
        ),
        ParamSpec(
            "real_time_factor",
            0.1,
            "free mode: simulated seconds per wall second",
            "-",
            lo=1e-4,
            hi=100.0,
        ),
        ParamSpec(
            "autostart",
            True,
            "start once every command subscription has matched a "
            "publisher (false: wait for /plant/start)",
            read_only=True,
        ),
        ParamSpec(
            "start_delay_s",
            0.5,
            "autostart: wait this long after matching",
            "s",
            lo=0.0,
            hi=3600.0,
            read_only=True,
        ),
        ParamSpec(
            "clock_every_steps",
            4,
            "publish /clock every this many steps (4: 1 kHz "
            "of simulated time, every node with use_sim_time receives it)",
            "steps",
            lo=1,
            hi=1_000_000,
            read_only=True,
        ),
        ParamSpec(
            "publish_truth",
            True,
            "publish /<dg>/plant_truth (true state, abc waveforms)",
            read_only=True,
        ),
        ParamSpec(
            "truth_every_steps",
            10,
            "steps per plant_truth message (a block of rows: "
            "fewer, larger messages; each message costs ~65 us of CPU per end)",
            "steps",
            lo=1,
            hi=100_000,
            read_only=True,
        ),
    ]


class CommandLatency:
    """Per DG the wall time from measurement k handed to DDS to that DG's command of step
    k received here (both ends on this process's clock): two DDS hops, the controller's
    wait and compute. The first command of a step counts; other steps' are ignored."""

    def __init__(self, dgs, n_steps: int):
        self.sent = {dg: np.full(max(n_steps, 1), np.nan) for dg in dgs}
        self.latency = {dg: np.full(max(n_steps, 1), np.nan) for dg in dgs}

    def measurement_out(self, dg: str, k: int, now: float) -> None:
        self.sent[dg][k] = now

    def command_in(self, dg: str, k: int, now: float) -> None:
        lat = self.latency[dg]
        if 0 <= k < len(lat) and lat[k] != lat[k]:  # NaN: the first command of step k
            lat[k] = now - self.sent[dg][k]

    def recent(self, k: int, window: int = 1000) -> dict[str, float]:
        """``latency.<dg>.{median,p99}_us`` of the last ``window`` steps before step ``k``
        timed (the health report's values: the dashboard shows them while running)."""
        out = {}
        for dg, lat in self.latency.items():
            got = lat[max(0, k - window) : k]
            got = 1e6 * got[np.isfinite(got)]
            if got.size:
                out[f"latency.{dg}.median_us"] = round(float(np.median(got)), 1)
                out[f"latency.{dg}.p99_us"] = round(float(np.percentile(got, 99)), 1)
        return out

    def done_values(self) -> dict[str, str]:
        """``latency.<dg>.{median,p99,max}_us`` and ``latency.<dg>.n`` of the steps timed."""
        out = {}
        for dg, lat in self.latency.items():
            got = 1e6 * lat[np.isfinite(lat)]
            out[f"latency.{dg}.n"] = str(got.size)
            if got.size:
                for key, v in (
                    ("median", np.median(got)),
                    ("p99", np.percentile(got, 99)),
                    ("max", got.max()),
                ):
                    out[f"latency.{dg}.{key}_us"] = f"{v:.1f}"
        return out


class PlantSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("plant_sim", **kwargs)
        self._specs = plant_specs()
        p = declare(self, self._specs)
        self.run_id = declared_run_id(p)
        try:
            self.scenario = load_scenario(p["scenario"])
        except (ValueError, FileNotFoundError) as exc:
            raise ParameterError(f"parameter 'scenario': {exc}") from None
        self.sim = make_simulator(self.scenario, seed=int(p["seed"]))
        self.mode = p["mode"]
        self.rtf = float(p["real_time_factor"])
        self.autostart = bool(p["autostart"])
        self.start_delay_s = float(p["start_delay_s"])
        self.clock_every = int(p["clock_every_steps"])
        self.publish_truth = bool(p["publish_truth"])
        self.truth_every = int(p["truth_every_steps"])
        self._truth_k0 = 0
        self._missed_log: list[tuple[bool, ...]] = []
        log = self.sim.log
        self.grid = self.sim.frames.rotating  # a network scenario: DG frames turn
        self._truth_fields = [f for f in TRUTH_FIELDS if hasattr(type(log), f)]
        if self.grid:
            self._truth_fields += list(GRID_TRUTH_FIELDS)
        self.bus_names = tuple(log.bus_names) if self.grid else ()

        self.dgs = tuple(self.sim.dg_names)
        self.barrier = LockstepBarrier(
            self.dgs, float(p["timeout_s"]), free_running=self.mode == "free"
        )
        self.started = False
        self.finished = False
        self._ready_since: float | None = None
        self._t_start = 0.0
        self._row_codec = codec.RowCodec()
        # wall time [s] summed over steps: commands' round trip (measurement published ->
        # last command in), plant step until the next measurement is out, whole advance
        self._timing = [0.0, 0.0, 0.0]
        # per DG and step: measurement k handed to DDS -> that DG's command k in [s]
        self._latency = CommandLatency(self.sim.dg_names, self.sim.n_steps)

        self._create_dg_endpoints()
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK)
        self._clock_msg = Clock()
        self.pub_done = self.create_publisher(DiagnosticStatus, topics.DONE, qos.LATCHED)
        self.sub_start = self.create_subscription(
            String, topics.START, guarded(self, self._on_start, "start"), qos.LATCHED_IN
        )

        self._steady = steady_clock()
        self._poll = self.create_timer(
            0.02, guarded(self, self._poll_start, "autostart"), clock=self._steady
        )
        self._watchdog = None
        self._free_timer = None
        self.reports = attach_reports(
            self,
            "plant",
            self._specs,
            inputs={f"command.{dg}": sub for dg, sub in zip(self.dgs, self.subs_cmd, strict=True)},
            counters=self._counters,
            apply=self._apply_param,
            active=lambda: self.started and not self.finished,
            values=lambda: {
                "sim_time_s": float(self.sim.t),
                "mode": self.mode,
                **self._latency.recent(self.sim.k),
            },
            extra_ready=lambda: (True, "running" if self.started else "ready"),
            run_id=self.run_id,
        )
        self.get_logger().info(
            f"scenario {self.scenario.name}: {len(self.dgs)} DG(s) {list(self.dgs)}, "
            f"{self.sim.n_steps} steps of {self.sim.T_s * 1e6:.0f} us, mode {self.mode}, "
            f"{'autostart' if self.autostart else 'waiting for ' + topics.START}"
        )

    def _create_dg_endpoints(self) -> None:
        """Per DG: measurement and truth publishers, the command subscription (taken only
        from the run's messages of that DG, within its bounds), in the run's frame."""
        self.frames = {dg: run_frame(self.run_id, f"{dg}/dq") for dg in self.dgs}
        self.expect = {dg: expected_frame(self.run_id, f"{dg}/dq") for dg in self.dgs}
        self.bounds = {dg: SignalBounds.of(self.scenario.dgs[dg].nominal) for dg in self.dgs}
        self.counts = {"bad_messages": 0, "foreign_messages": 0}
        self.pub_meas, self.pub_truth, self.subs_cmd = {}, {}, []
        self._meas_w, self._truth_w = {}, {}
        self._cmd_readers = {dg: wire.JointStateReader() for dg in self.dgs}  # raw commands
        for dg in self.dgs:
            self.pub_meas[dg] = self.create_publisher(
                JointState, topics.dg_topic(dg, topics.MEASUREMENT), qos.LOCKSTEP
            )
            if self.publish_truth:
                self.pub_truth[dg] = self.create_publisher(
                    JointState, topics.dg_topic(dg, topics.TRUTH), qos.RECORD
                )
            frame = self.frames[dg]
            self._meas_w[dg] = wire.JointStateSerializer(frame, signals.MEASUREMENT_CHANNELS)
            self._truth_w[dg] = wire.JointStateSerializer(frame)
            self.subs_cmd.append(
                self.create_subscription(
                    JointState,
                    topics.dg_topic(dg, topics.COMMAND),
                    guarded(self, lambda data, dg=dg: self._on_command(dg, data), f"command {dg}"),
                    qos.LOCKSTEP_IN,
                    raw=True,
                )
            )
        self.pub_bus = None
        if self.publish_truth and self.grid:
            self.pub_bus = self.create_publisher(JointState, topics.BUS_TRUTH, qos.RECORD)
            self._bus_w = wire.JointStateSerializer(run_frame(self.run_id, "common/dq"))

    # ---- parameters / status ---------------------------------------------------------
    def _apply_param(self, name: str, value) -> None:
        if name == "timeout_s":
            self.barrier.timeout_s = float(value)
        elif name == "real_time_factor":
            self.rtf = float(value)
            if self._free_timer is not None:
                self._free_timer.cancel()
                self.destroy_timer(self._free_timer)
                self._start_free_timer()

    def _start_free_timer(self) -> None:
        self._free_timer = self.create_timer(
            self.sim.T_s / self.rtf, guarded(self, self._free_tick, "free tick"), clock=self._steady
        )

    def _counters(self) -> dict:
        c = {"step": self.sim.k, "n_steps": self.sim.n_steps, "finished": self.finished}
        return c | self.counts | self._command_counts()

    def _command_counts(self) -> dict[str, int]:
        """The barrier's counts per DG: ``missed.<dg>``, ``late_commands.<dg>``, ..."""
        b = self.barrier
        out = {}
        for key, per_dg in (
            ("missed", b.missed),
            ("late_commands", b.late),
            ("duplicate_commands", b.duplicate),
            ("future_commands", b.future),
        ):
            out.update({f"{key}.{dg}": n for dg, n in per_dg.items()})
        return out

    # ---- start -----------------------------------------------------------------------
    def _poll_start(self) -> None:
        if self.started:
            return
        if not self.autostart:
            return
        ready, _ = self.reports.readiness.status()
        now = time.monotonic()
        if not ready:
            self._ready_since = None
        elif self._ready_since is None:
            self._ready_since = now
        elif now - self._ready_since >= self.start_delay_s:
            self._start()

    def _on_start(self, msg: String) -> None:
        """/plant/start carries the run id: only this run's orchestrator starts the plant."""
        if self.run_id and msg.data != self.run_id:
            count_rejected(
                self, topics.START, Rejected("foreign_messages", f"run '{msg.data[:64]}'")
            )
            return
        if not self.started:
            self._start()

    def _start(self) -> None:
        self.started = True
        self._poll.cancel()
        self._t_start = time.monotonic()
        self.get_logger().info("run started")
        if self.sim.n_steps == 0:
            self._finish()
            return
        if self.mode == "lockstep":
            self._watchdog = self.create_timer(
                min(max(self.barrier.timeout_s / 4.0, 1e-3), 0.1),
                guarded(self, self._check_timeout, "command timeout"),
                clock=self._steady,
            )
        else:
            self._start_free_timer()
        self._publish_measurements()

    # ---- lockstep: commands and timers in, steps out ---------------------------------
    def _on_command(self, dg: str, data: bytes) -> None:
        try:
            msg = self._cmd_readers[dg].read(data)
            step, u, f = wire.decode_command(msg, self.bounds[dg], self.expect[dg])
        except ValueError as exc:
            count_rejected(self, f"command of {dg}", exc)
            return
        self._latency.command_in(dg, step, time.perf_counter())
        if self.barrier.command(dg, step, u, f):
            self._timing[0] += time.monotonic() - self.barrier.opened_at
            self._advance()

    def _check_timeout(self) -> None:
        missing = self.barrier.overdue(time.monotonic())
        if missing:
            self.get_logger().warn(
                f"step {self.sim.k}: no command from {list(missing)} within "
                f"{self.barrier.timeout_s} s; holding the previous command",
                throttle_duration_sec=1.0,
            )
            self._advance()

    def _free_tick(self) -> None:
        if self.started and not self.finished:
            self._advance()

    def _advance(self) -> None:
        """Apply the commands of step k (the previous ones held for missing DGs), step."""
        t0 = time.monotonic()
        sim = self.sim
        k = sim.k
        cmds = self.barrier.take(sim.u_prev)
        if self.grid:  # a DG without a frequency this step keeps its last one
            sim.make_step(cmds.u, frequencies=cmds.frequencies)
        else:
            sim.make_step(cmds.u)
        if sim.k < sim.n_steps:
            self._publish_measurements()  # the critical path first
        self._timing[1] += time.monotonic() - t0
        if self.publish_truth:
            self._publish_truth(k, cmds.missed)
        if sim.k % self.clock_every == 0 or sim.k >= sim.n_steps:
            self._clock_msg.clock = wire.stamp(sim.t)
            self.pub_clock.publish(self._clock_msg)
        self._timing[2] += time.monotonic() - t0
        if sim.k >= sim.n_steps:
            self._finish()

    def _publish_measurements(self) -> None:
        meas = self.sim.measure()
        self.barrier.open(time.monotonic())
        for dg in self.dgs:
            m = meas[dg]
            msg = self._meas_w[dg].fill(m.t, m.values())
            self._latency.measurement_out(dg, self.sim.k, time.perf_counter())
            self.pub_meas[dg].publish(msg)

    def _publish_truth(self, k: int, missed_now: tuple[bool, ...]) -> None:
        """Note step k's missed flags; every truth_every steps (and at the end) publish
        the block of steps since the last one, gathered from the simulator's log."""
        self._missed_log.append(missed_now)
        k0 = self._truth_k0
        if k + 1 - k0 < self.truth_every and k + 1 < self.sim.n_steps:
            return
        self._truth_k0 = k + 1
        missed = np.array(self._missed_log, dtype=float)
        self._missed_log = []
        log = self.sim.log
        ns = self.sim.substeps
        n = k + 1 - k0
        fine = slice(k0 * ns, (k + 1) * ns)
        t_fine = np.arange(k0 * ns, (k + 1) * ns) * log.h_fine  # as log.t_fine, elementwise
        theta = log.omega * t_fine
        per_step = log.steps(self._truth_fields, k0, k + 1)
        v_f, io_f = log.abc_source_fine(0), log.abc_source_fine(4)
        t = log.t[k0 : k + 1]
        for i, dg in enumerate(self.dgs):
            block = {"step": np.arange(k0, k + 1, dtype=float), "t": t}
            for name, d in per_step.items():
                block[name] = np.asarray(d[dg], dtype=float)
            block["missed"] = missed[:, i]
            block["t_fine"] = t_fine.reshape(n, ns)
            for key, d in (("v_abc", v_f[dg][fine]), ("i_o_abc", io_f[dg][fine])):
                abc = inv_park(d[:, 0], d[:, 1], theta)  # (3, n ns)
                block[key] = abc.reshape(3, n, ns).transpose(1, 0, 2)
            names, values = self._row_codec.encode(block)
            self.pub_truth[dg].publish(self._truth_w[dg].fill(float(t[0]), values, names))
        if self.pub_bus is not None:
            block = {"step": np.arange(k0, k + 1, dtype=float), "t": t}
            v_dq, f_hz, v_fine = log.bus_v_dq, log.bus_frequency, log.bus_v_dq_fine
            for b in self.bus_names:
                block[f"{b}.v_dq"] = np.asarray(v_dq[b][k0 : k + 1], dtype=float)
                block[f"{b}.f_hz"] = np.asarray(f_hz[b][k0 : k + 1], dtype=float)
                d = v_fine[b][fine]
                abc = inv_park(d[:, 0], d[:, 1], theta)
                block[f"{b}.v_abc"] = abc.reshape(3, n, ns).transpose(1, 0, 2)
            names, values = self._row_codec.encode(block)
            self.pub_bus.publish(self._bus_w.fill(float(t[0]), values, names))

    def _finish(self) -> None:
        self.finished = True
        for t in (self._watchdog, self._free_timer):
            if t is not None:
                t.cancel()
        wall = time.monotonic() - self._t_start
        sim = self.sim
        total_missed = sum(self.barrier.missed.values())
        st = DiagnosticStatus(
            level=DiagnosticStatus.OK if total_missed == 0 else DiagnosticStatus.WARN,
            name=self.get_fully_qualified_name(),
            message=f"done: {sim.k} steps, {sim.t:.6f} s simulated in {wall:.3f} s wall",
            hardware_id=self.scenario.name,
        )
        values = {
            "run_id": self.run_id,
            "steps": str(sim.k),
            "sim_time_s": repr(sim.t),
            "wall_time_s": repr(wall),
            "mode": self.mode,
        }
        values.update({key: str(n) for key, n in self._command_counts().items()})
        n = max(sim.k, 1)
        for key, v in zip(
            ("round_trip_us", "step_critical_us", "advance_us"), self._timing, strict=True
        ):
            values[f"timing.{key}"] = f"{1e6 * v / n:.1f}"
        values.update(self._latency.done_values())
        for j, (t, text) in enumerate(sim.log.events):
            values[f"event.{j}.t"] = repr(float(t))
            values[f"event.{j}.text"] = str(text)
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self.pub_done.publish(st)
        self.get_logger().info(st.message + (f", {total_missed} missed" if total_missed else ""))


def main(args=None) -> int:
    return run_node(PlantSimNode, args=args, name="plant_sim")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
