"""``lrmpc`` node: one DG's controller (LRMPC, RMPC, MPC or PI) as a thin ROS adapter.

    lrmpc --ros-args -r __ns:=/dg1 --params-file config/lrmpc.yaml -p controller:=pi

Subscribes ``measurement`` (step k), ``gp_estimate`` (the estimate FOR step k, published
during k-1) and ``reference``; publishes ``command`` (u_k, stamped t_k) and
``controller_status`` (the recorded row of each step plus ``ros.*`` node flags, in
blocks of ``status_every_steps`` rows), all in the DG's namespace.

When step k is computed is decided by :class:`lrmpc_ros.nodes.step_join.StepJoin`, fed
with every decoded message and a steady-clock timer (at half of ``estimate_timeout_s``):
as soon as the measurement of k and the estimate for k are both in (at k = 0 there is no
estimate: None, as in-process); without the estimate once it is ``estimate_timeout_s``
late, or when the measurement of k+1 arrives first (flagged ``ros.estimate_timeout``).
The controller core is the same object the in-process runner uses
(lrmpc_ros.control.factory.make_controller) with the same settings, so both modes give
the same commands.

With ``wait_for_reference`` (droop, network scenarios) step k also waits for the droop
node's reference OF step k (``reference`` with a ``step`` channel: v*, omega, f, P, Q),
released by the same timeout (then the last reference is held), and the command carries
that step's frequency ``f`` [Hz] for the plant: the in-process run's data flow. A
``reference`` without a ``step`` channel (v_d, v_q, optional omega) sets the reference
from the next step on.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from lrmpc_ros.common import codec, signals, topics
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.inbound import expected_frame, run_frame
from lrmpc_ros.control import design_table
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.factory import CONTROLLERS, make_controller
from lrmpc_ros.control.record_row import controller_row
from lrmpc_ros.control.tube_controller import TubeControllerConfig
from lrmpc_ros.nodes.estimate_codec import EstimateDecoder
from lrmpc_ros.nodes.step_join import ReadyStep, StepJoin
from lrmpc_ros.ros_common import qos, wire
from lrmpc_ros.ros_common.node import (
    attach_reports,
    count_rejected,
    guard_clock,
    guarded,
    namespace_dg,
    run_node,
    steady_clock,
)
from lrmpc_ros.ros_common.params import (
    MODEL_PREFIX,
    ParameterError,
    ParamSpec,
    declare,
    declare_core_overrides,
    declared_run_id,
    model_of,
    model_specs,
    run_id_spec,
)

#: wall time a step may wait for its estimate (or droop reference) when changed at run time
#: [s]: far above a loop round trip (~2 ms), so that lockstep results never depend on load
ESTIMATE_TIMEOUT_MIN_S = 0.1


def controller_specs(v_ref_abs: float) -> list[ParamSpec]:
    """The adapter's own parameters; the reference within +-``v_ref_abs`` (the state
    constraint set X of the controllers)."""
    v_peak = DGParameters().v_peak
    return [
        ParamSpec(
            "controller", "lrmpc", "controller of this DG", read_only=True, choices=CONTROLLERS
        ),
        ParamSpec(
            "reference.v_d",
            v_peak,
            "d-axis voltage reference, until /<dg>/reference publishes one; inside the state "
            "constraint set X",
            "V",
            lo=-v_ref_abs,
            hi=v_ref_abs,
        ),
        ParamSpec(
            "reference.v_q",
            0.0,
            "q-axis voltage reference; inside X",
            "V",
            lo=-v_ref_abs,
            hi=v_ref_abs,
        ),
        ParamSpec(
            "estimate_timeout_s",
            1.0,
            "wall time to wait for the GP estimate of step k once its measurement is "
            "there; then step k is computed without it (flagged). Lockstep: keep it "
            "large so results never depend on load",
            "s",
            lo=0.0,
            hi=3600.0,
            runtime_lo=ESTIMATE_TIMEOUT_MIN_S,
        ),
        ParamSpec(
            "wait_for_estimate",
            True,
            "wait for the estimate of step k (False: use it only if already there)",
            read_only=True,
        ),
        ParamSpec(
            "wait_for_reference",
            False,
            "droop: compute step k only with the reference of step k from the droop "
            "node (/<dg>/reference with a step channel) and send its frequency f in the "
            "command; the same estimate_timeout_s releases a late one",
            read_only=True,
        ),
        ParamSpec(
            "status_every_steps",
            10,
            "controller_status rows per message (per-step rows sent in blocks: each "
            "message costs ~65 us of CPU per end); a block older than 50 ms is sent "
            "anyway",
            "steps",
            lo=1,
            hi=100_000,
            read_only=True,
        ),
    ]


ADAPTER_PREFIXES = ("reference.", MODEL_PREFIX)


def reference_limit_pu(core: dict) -> float:
    """v_max_pu of the controller's state constraint set X (``mpc.v_max_pu``)."""
    value = core.get("mpc.v_max_pu", TubeControllerConfig.v_max_pu)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ParameterError(f"parameter 'mpc.v_max_pu' must be a number > 0, got {value!r}")
    return float(value)


class LrmpcNode(Node):
    def __init__(self, **kwargs):
        super().__init__("lrmpc", **kwargs)
        self.dg = namespace_dg(self)
        p = self._declare_parameters()
        self.kind = p["controller"]
        self.controller = make_controller(self.kind, self.model, self._core)
        self.r = np.array([float(p["reference.v_d"]), float(p["reference.v_q"])])
        self.omega: float | None = None
        self.wait_for_reference = bool(p["wait_for_reference"])
        self.join = StepJoin(
            float(p["estimate_timeout_s"]),
            bool(p["wait_for_estimate"]),
            self.wait_for_reference,
            window=self.bounds.step_window,
        )
        self.f_hz: float | None = None  # the droop frequency last received (sent in commands)

        self._est_decoder = EstimateDecoder(self.bounds)
        self.counts = dict.fromkeys(
            ("steps", "fallbacks", "solver_failures", "w_outside", "invalid_outputs"), 0
        )
        self.counts.update(dict.fromkeys(("bad_messages", "foreign_messages"), 0))
        self._last = {"status": "none", "step_time_us": 0.0}
        self._create_endpoints(p["status_every_steps"])
        required = (
            [self.sub_meas]
            + ([self.sub_est] if self.join.wait_for_estimate else [])
            + ([self.sub_ref] if self.wait_for_reference else [])
        )
        self.reports = attach_reports(
            self,
            self.dg,
            self._specs,
            inputs={"measurement": self.sub_meas, "gp_estimate": self.sub_est},
            required=required,
            counters=self._counters,
            apply=self._apply_param,
            fixed=self._core,
            values=lambda: {
                "controller": self.kind,
                **self._last,
                "reference.v_d": float(self.r[0]),
                "reference.v_q": float(self.r[1]),
            },
            run_id=self.run_id,
        )
        guard_clock(self)
        gain = getattr(self.controller, "ancillary", None)
        design = ""
        if gain is not None:  # rmpc / lrmpc: where the robust K came from (start-up cost)
            design = (
                f", robust K stored ({design_table.table_path()})"
                if gain.evaluations == 0
                else f", robust K searched ({gain.seconds:.1f} s)"
            )
        self.get_logger().info(
            f"{self.kind} controller for {self.dg} ready: r = {self.r.tolist()} V, "
            f"estimate timeout {self.join.timeout_s} s, run '{self.run_id}'{design}"
        )

    def _declare_parameters(self) -> dict:
        """Run id and model first (the signal bounds follow from them and from the core's
        constraint set), then the core settings as given, then the adapter's own."""
        base_specs = [run_id_spec(), *model_specs()]
        base = declare(self, base_specs)
        self.run_id = declared_run_id(base)
        self.model = model_of(base)
        adapter = {s.name for s in controller_specs(1.0)} | set(base)
        self._core = declare_core_overrides(self, adapter, ADAPTER_PREFIXES, "controller")
        self.bounds = SignalBounds.of(self.model, reference_limit_pu(self._core))
        specs = controller_specs(self.bounds.v_ref_abs)
        self._specs = base_specs + specs
        return declare(self, specs)

    def _create_endpoints(self, status_every_steps: int) -> None:
        self.frame = run_frame(self.run_id, f"{self.dg}/dq")  # what it sends
        self.expect = expected_frame(self.run_id, f"{self.dg}/dq")  # what it takes
        self._cmd = wire.JointStateSerializer(
            self.frame,
            signals.COMMAND_CHANNELS_F if self.wait_for_reference else signals.COMMAND_CHANNELS,
        )
        self._status = wire.JointStateSerializer(self.frame)
        self._status_rows = codec.BlockWriter(
            status_every_steps,
            lambda t0, names, values: self.pub_status.publish(self._status.fill(t0, values, names)),
        )
        self.pub_cmd = self.create_publisher(JointState, topics.COMMAND, qos.LOCKSTEP)
        self.pub_status = self.create_publisher(JointState, topics.STATUS, qos.RECORD)
        # raw subscriptions: each input's bytes read by its own JointStateReader
        self._readers = {key: wire.JointStateReader() for key in ("meas", "est", "ref")}
        self.sub_meas = self.create_subscription(
            JointState,
            topics.MEASUREMENT,
            guarded(self, self._on_measurement, "measurement"),
            qos.LOCKSTEP_IN,
            raw=True,
        )
        self.sub_est = self.create_subscription(
            JointState,
            topics.ESTIMATE,
            guarded(self, self._on_estimate, "gp_estimate"),
            qos.LOCKSTEP_IN,
            raw=True,
        )
        self.sub_ref = self.create_subscription(
            JointState,
            topics.REFERENCE,
            guarded(self, self._on_reference, "reference"),
            qos.REFERENCE,
            raw=True,
        )
        self._steady = steady_clock()
        self._watchdog = None
        self._start_watchdog()
        self._flusher = self.create_timer(
            0.05, guarded(self, self._flush_status, "status flush"), clock=self._steady
        )

    # ---- parameters ----------------------------------------------------------------
    def _apply_param(self, name: str, value) -> None:
        if name == "reference.v_d":
            self.r = np.array([float(value), self.r[1]])
        elif name == "reference.v_q":
            self.r = np.array([self.r[0], float(value)])
        elif name == "estimate_timeout_s":
            self.join.timeout_s = float(value)
            self._start_watchdog()

    def _start_watchdog(self) -> None:
        """The timeout is checked at half its period, on the steady clock."""
        if self._watchdog is not None:
            self._watchdog.cancel()
            self.destroy_timer(self._watchdog)
        self._watchdog = self.create_timer(
            max(self.join.timeout_s / 2.0, 1e-3),
            guarded(self, self._check_timeout, "estimate timeout"),
            clock=self._steady,
        )

    def _counters(self) -> dict:
        return {**self.counts, **self.join.counts}

    # ---- callbacks: messages and timers in, joined steps out -------------------------
    def _on_measurement(self, data: bytes) -> None:
        try:
            msg = self._readers["meas"].read(data)
            m = wire.decode_measurement(msg, self.bounds, self.expect)
        except ValueError as exc:
            count_rejected(self, "measurement", exc)
            return
        self._compute_ready(self.join.on_measurement(m, time.perf_counter()))

    def _on_estimate(self, data: bytes) -> None:
        try:
            msg = self._readers["est"].read(data)
            step, est = self._est_decoder.decode(*wire.channels(msg, self.expect))
        except ValueError as exc:
            count_rejected(self, "gp_estimate", exc)
            return
        self._compute_ready(self.join.on_estimate(step, est))

    def _on_reference(self, data: bytes) -> None:
        """The droop node's reference of one step (a ``step`` channel), or a reference
        set from outside (v_d, v_q, optional omega), inside the constraint set X."""
        try:
            msg = self._readers["ref"].read(data)
            if msg.name[:1] == ["step"]:
                ref = wire.decode_droop_reference(msg, self.bounds, self.expect)
            else:
                self.r, self.omega = wire.decode_reference(msg, self.bounds, self.expect)
                return
        except ValueError as exc:
            count_rejected(self, "reference", exc)
            return
        self._compute_ready(self.join.on_reference(ref))

    def _check_timeout(self) -> None:
        self._compute_ready(self.join.on_tick(time.perf_counter()))

    def _flush_status(self) -> None:
        b = self._status_rows
        if b.rows and time.perf_counter() - b.last_add >= 0.05:
            b.flush()

    # ---- the step --------------------------------------------------------------------
    def _compute_ready(self, ready: list[ReadyStep]) -> None:
        for step in ready:
            self._compute_step(step)

    def _compute_step(self, step: ReadyStep) -> None:
        t_in = time.perf_counter()
        m, est, ref = step.measurement, step.estimate, step.reference
        k = m.k
        if ref is not None:  # droop: this step's reference and frequency (held if one is late)
            self.r, self.omega, self.f_hz = ref.r, ref.omega, ref.f_hz
        r = self.r
        out = self.controller.command(ControllerInput(k, m.t, m.x, m.i_o_dq, r, est, self.omega))
        if not self._valid_command(out.u):
            self.counts["invalid_outputs"] += 1  # never sent: the plant holds the last one
            self.get_logger().error(f"step {k}: controller output {out.u} not sent")
            return
        if self.wait_for_reference:
            f = self.f_hz if self.f_hz is not None else math.nan
            self.pub_cmd.publish(self._cmd.fill(m.t, (float(k), out.u[0], out.u[1], f)))
        else:
            self.pub_cmd.publish(self._cmd.fill(m.t, (float(k), out.u[0], out.u[1])))
        t_out = time.perf_counter()
        # off the critical path: the plant is already stepping
        self.controller.finish_step()  # completes out.margins and out.extra
        self.counts["steps"] += 1
        self.counts["w_outside"] += out.extra.get("w_inside") == 0.0  # missing: not reported
        fallback = bool(getattr(out, "fallback", False))
        self.counts["fallbacks"] += fallback
        self.counts["solver_failures"] += out.status == "ancillary"  # no QP, no candidate
        self._last = {"status": out.status, "step_time_us": float(out.step_time_us)}
        row = controller_row(k, m.t, m, r, out, est)
        if self.wait_for_reference:  # as the in-process run records it
            row.update(
                ref.row
                if ref is not None
                else dict.fromkeys(("p", "q", "p_filt", "q_filt", "f_hz"), math.nan)
            )
        row["ros.estimate_used"] = float(est is not None)
        row["ros.estimate_timeout"] = float(step.timed_out)
        row["ros.fallback"] = float(fallback)
        row["ros.compute_us"] = 1e6 * (t_out - t_in)  # step start .. command published
        row["ros.estimate_wait_us"] = 1e6 * (t_in - step.arrived)  # measurement in .. step start
        self._status_rows.add(m.t, row, t_out)

    def _valid_command(self, u: np.ndarray) -> bool:
        """A command the plant would take: two finite values within the DG's bound."""
        u = np.asarray(u)
        if u.shape != (2,):
            return False
        u_d, u_q = u.tolist()  # two Python floats: a tenth of np.all's cost, every step
        return abs(u_d) <= self.bounds.u_abs and abs(u_q) <= self.bounds.u_abs  # NaN: False

    def destroy_node(self):
        self._status_rows.flush()
        close = getattr(self.controller, "close", None)
        if callable(close):
            close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(LrmpcNode, args=args, name="lrmpc")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
