"""``lrmpc`` node: one DG's controller (LRMPC, RMPC, MPC or PI) as a thin ROS adapter.

    lrmpc --ros-args -r __ns:=/dg1 --params-file config/lrmpc.yaml -p controller:=pi

Subscribes ``measurement`` (step k), ``gp_estimate`` (the estimate FOR step k, published
during k-1) and ``reference``; publishes ``command`` (u_k, stamped t_k) and
``controller_status`` (the recorded row of each step plus ``ros.*`` node flags, in
blocks of ``status_every_steps`` rows), all in the DG's namespace. Step k is computed as
soon as the measurement of k and the estimate for k are both there (at k = 0 there is no
estimate: None, as in-process). If the estimate is ``estimate_timeout_s`` late (steady
clock, checked at half that period) the
step is computed without it and flagged ``ros.estimate_timeout``; a measurement of k+1
arriving while k still waits also releases k. The controller core is the same object the
in-process runner uses (lrmpc_ros.control.factory.make_controller) with the same
settings, so both modes give the same commands.

With ``wait_for_reference`` (droop, network scenarios) step k also waits for the droop
node's reference OF step k (``reference`` with a ``step`` channel: v*, omega, f, P, Q),
released by the same timeout (then the last reference is held), and the command carries
that step's frequency ``f`` [Hz] for the plant: run_inprocess_network's data flow.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import fields

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from lrmpc_ros.common import codec, dataclass_codec, signals, topics
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.factory import CONTROLLERS, make_controller
from lrmpc_ros.control.record_row import controller_row
from lrmpc_ros.ros_common import qos, wire
from lrmpc_ros.ros_common.diagnostics import attach_health
from lrmpc_ros.ros_common.node import Readiness, run_node, steady_clock
from lrmpc_ros.ros_common.params import (
    ParamSpec,
    declare,
    declare_core_overrides,
    on_set_callback,
)
from lrmpc_ros.ros_common.wire import accept_measurement

_UNITS = {
    "R_f": "ohm",
    "L_f": "H",
    "C_f": "F",
    "f_0": "Hz",
    "S_base": "VA",
    "V_base": "V",
    "V_dc": "V",
    "T_s": "s",
    "delay": "s",
    "transformer_ratio": "-",
}


def model_specs() -> list[ParamSpec]:
    """``model.*``: the DG's nominal parameters (what the controller knows), read-only."""
    d = DGParameters()
    return [
        ParamSpec(
            f"model.{f.name}",
            float(getattr(d, f.name)),
            f"nominal DG parameter {f.name} (default: Table I, corrected)",
            _UNITS.get(f.name, ""),
            read_only=True,
            positive=True,
        )
        for f in fields(DGParameters)
    ]


def controller_specs() -> list[ParamSpec]:
    v_peak = DGParameters().v_peak
    return [
        ParamSpec(
            "controller", "lrmpc", "controller of this DG", read_only=True, choices=CONTROLLERS
        ),
        ParamSpec(
            "reference.v_d",
            v_peak,
            "d-axis voltage reference, until /<dg>/reference publishes one",
            "V",
            lo=-5000.0,
            hi=5000.0,
        ),
        ParamSpec("reference.v_q", 0.0, "q-axis voltage reference", "V", lo=-5000.0, hi=5000.0),
        ParamSpec(
            "estimate_timeout_s",
            1.0,
            "wall time to wait for the GP estimate of step k once its measurement is "
            "there; then step k is computed without it (flagged). Lockstep: keep it "
            "large so results never depend on load",
            "s",
            lo=0.0,
            hi=3600.0,
        ),
        ParamSpec(
            "wait_for_estimate",
            True,
            "wait for the estimate of step k (False: use it only if already there)",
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


ADAPTER_PREFIXES = ("reference.", "model.")


class LrmpcNode(Node):
    def __init__(self, **kwargs):
        super().__init__("lrmpc", **kwargs)
        self.dg = self.get_namespace().strip("/") or "dg1"
        self._specs = controller_specs() + model_specs()
        p = declare(self, self._specs)
        adapter = {s.name for s in self._specs}
        self._core = declare_core_overrides(self, adapter, ADAPTER_PREFIXES, "controller")
        model = DGParameters.from_dict(
            {k[len("model.") :]: v for k, v in p.items() if k.startswith("model.")}
        )
        self.kind = p["controller"]
        self.controller = make_controller(self.kind, model, self._core)
        self.r = np.array([float(p["reference.v_d"]), float(p["reference.v_q"])])
        self.omega: float | None = None
        self.timeout_s = float(p["estimate_timeout_s"])
        self.wait_for_estimate = bool(p["wait_for_estimate"])
        self.wait_for_reference = bool(p["wait_for_reference"])
        self._refs: dict[int, signals.DroopReference] = {}
        self.f_hz: float | None = None  # the droop frequency last received (sent in commands)
        self._param_cb = on_set_callback(self._specs, self._apply_param, fixed=self._core)

        self._estimates: dict[int, object] = {}
        self._pending: signals.Measurement | None = None
        self._pending_since = 0.0
        self._next_k = 0
        self._t_meas = 0.0
        self._est_codec = dataclass_codec.DataclassCodec()
        self.counts = {
            "steps": 0,
            "estimate_timeouts": 0,
            "late_estimates": 0,
            "stale_measurements": 0,
            "fallbacks": 0,
            "solver_failures": 0,
            "bad_messages": 0,
            "reference_timeouts": 0,
            "late_references": 0,
        }
        self._last = {"status": "none", "solve_time_us": 0.0}

        frame = f"{self.dg}/dq"
        self._cmd = wire.JointStateWriter(
            frame,
            signals.COMMAND_CHANNELS_F if self.wait_for_reference else signals.COMMAND_CHANNELS,
        )
        self._status = wire.JointStateWriter(frame)
        self._status_rows = codec.BlockWriter(
            p["status_every_steps"],
            lambda t0, names, values: self.pub_status.publish(self._status.fill(t0, values, names)),
        )
        self.pub_cmd = self.create_publisher(JointState, topics.COMMAND, qos.LOCKSTEP)
        self.pub_status = self.create_publisher(JointState, topics.STATUS, qos.RECORD)
        self.sub_meas = self.create_subscription(
            JointState, topics.MEASUREMENT, self._on_measurement, qos.LOCKSTEP
        )
        self.sub_est = self.create_subscription(
            JointState, topics.ESTIMATE, self._on_estimate, qos.LOCKSTEP
        )
        self.sub_ref = self.create_subscription(
            JointState, topics.REFERENCE, self._on_reference, qos.REFERENCE
        )
        self._steady = steady_clock()
        self._watchdog = self.create_timer(
            max(self.timeout_s / 2.0, 1e-3), self._check_timeout, clock=self._steady
        )
        self._flusher = self.create_timer(0.05, self._flush_status, clock=self._steady)
        required = (
            [self.sub_meas]
            + ([self.sub_est] if self.wait_for_estimate else [])
            + ([self.sub_ref] if self.wait_for_reference else [])
        )
        self.readiness = Readiness(self, self.dg, required, counters=lambda: self.counts)
        self.health = attach_health(
            self,
            self.dg,
            inputs={"measurement": self.sub_meas, "gp_estimate": self.sub_est},
            counters=lambda: self.counts,
            values=lambda: {
                "controller": self.kind,
                **self._last,
                "reference.v_d": float(self.r[0]),
                "reference.v_q": float(self.r[1]),
            },
        )
        self.add_on_set_parameters_callback(self._param_cb)
        self.health.watch_node_parameters()  # rejected changes show on /diagnostics
        self.get_logger().info(
            f"{self.kind} controller for {self.dg} ready: r = {self.r.tolist()} V, "
            f"estimate timeout {self.timeout_s} s"
        )

    # ---- parameters ----------------------------------------------------------------
    def _apply_param(self, name: str, value) -> None:
        if name == "reference.v_d":
            self.r = np.array([float(value), self.r[1]])
        elif name == "reference.v_q":
            self.r = np.array([self.r[0], float(value)])
        elif name == "estimate_timeout_s":
            self.timeout_s = float(value)
            self._watchdog.cancel()
            self.destroy_timer(self._watchdog)
            self._watchdog = self.create_timer(
                max(self.timeout_s / 2.0, 1e-3), self._check_timeout, clock=self._steady
            )
        elif name == "wait_for_estimate":
            self.wait_for_estimate = bool(value)

    # ---- callbacks -----------------------------------------------------------------
    def _on_measurement(self, msg: JointState) -> None:
        m = accept_measurement(self, msg, self._next_k, report_gaps=False)
        if m is None:
            return
        if self._pending is not None:  # k-1 still waits: the plant moved on, release it
            self._compute(self._pending, timed_out=True)
        self._t_meas = time.perf_counter()
        if self._inputs_ready(m.k):
            self._compute(m)
        else:
            self._pending = m
            self._pending_since = time.monotonic()

    def _on_estimate(self, msg: JointState) -> None:
        try:
            step, est = wire.decode_estimate(msg, self._est_codec)
        except (ValueError, TypeError) as exc:
            self.counts["bad_messages"] += 1
            self.get_logger().error(f"bad estimate: {exc}", throttle_duration_sec=1.0)
            return
        if step < self._next_k:
            self.counts["late_estimates"] += 1
            return
        self._estimates[step] = est
        self._release(step)

    def _inputs_ready(self, k: int) -> bool:
        """The inputs of step k besides its measurement are there (or not waited for)."""
        est_ok = k == 0 or not self.wait_for_estimate or k in self._estimates
        return est_ok and (not self.wait_for_reference or k in self._refs)

    def _release(self, step: int) -> None:
        p = self._pending
        if p is not None and p.k == step and self._inputs_ready(step):
            self._pending = None
            self._compute(p)

    def _on_reference(self, msg: JointState) -> None:
        try:
            if msg.name[:1] == ["step"]:  # the droop node's reference of one step
                ref = wire.decode_droop_reference(msg)
                if ref.k < self._next_k:
                    self.counts["late_references"] += 1
                    return
                self._refs[ref.k] = ref
                self._release(ref.k)
            else:
                self.r, self.omega = wire.decode_reference(msg)
        except ValueError as exc:
            self.counts["bad_messages"] += 1
            self.get_logger().error(f"bad reference ignored: {exc}")

    def _check_timeout(self) -> None:
        p = self._pending
        if p is not None and time.monotonic() - self._pending_since >= self.timeout_s:
            self._pending = None
            self._compute(p, timed_out=True)

    def _flush_status(self) -> None:
        b = self._status_rows
        if b.rows and time.perf_counter() - b.last_add >= 0.05:
            b.flush()

    # ---- the step --------------------------------------------------------------------
    def _compute(self, m: signals.Measurement, timed_out: bool = False) -> None:
        t_in = time.perf_counter()
        k = m.k
        est = self._estimates.pop(k, None)
        if self._estimates:
            for s in [s for s in self._estimates if s < k]:
                del self._estimates[s]
        ref = self._refs.pop(k, None)
        if self._refs:
            for s in [s for s in self._refs if s < k]:
                del self._refs[s]
        if ref is not None:  # droop: this step's reference and frequency (held if one is late)
            self.r, self.omega, self.f_hz = ref.r, ref.omega, ref.f_hz
        r = self.r
        out = self.controller.step(ControllerInput(k, m.t, m.x, m.i_o_dq, r, est, self.omega))
        if self.wait_for_reference:
            f = self.f_hz if self.f_hz is not None else math.nan
            self.pub_cmd.publish(self._cmd.fill(m.t, (float(k), out.u[0], out.u[1], f)))
        else:
            self.pub_cmd.publish(self._cmd.fill(m.t, (float(k), out.u[0], out.u[1])))
        t_out = time.perf_counter()
        self._next_k = k + 1
        # off the critical path: the plant is already stepping
        if timed_out:
            self.counts["estimate_timeouts"] += 1
        if self.wait_for_reference and ref is None:
            self.counts["reference_timeouts"] += 1
        self.counts["steps"] += 1
        fallback = bool(getattr(out, "fallback", False))
        self.counts["fallbacks"] += fallback
        self.counts["solver_failures"] += out.status == "ancillary"  # no QP, no candidate
        self._last = {"status": out.status, "solve_time_us": float(out.step_time_us)}
        row = controller_row(k, m.t, m, r, out, est)
        if self.wait_for_reference:  # as run_inprocess_network records it
            row.update(
                ref.row
                if ref is not None
                else dict.fromkeys(("p", "q", "p_filt", "q_filt", "f_hz"), math.nan)
            )
        row["ros.estimate_used"] = float(est is not None)
        row["ros.estimate_timeout"] = float(timed_out)
        row["ros.fallback"] = float(fallback)
        row["ros.compute_us"] = 1e6 * (t_out - t_in)  # estimate lookup .. command published
        row["ros.estimate_wait_us"] = 1e6 * (t_in - self._t_meas)  # measurement in .. compute
        self._status_rows.add(m.t, row, t_out)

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
