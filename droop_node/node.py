"""``droop`` node: one DG's droop power sharing as a thin ROS adapter.

    droop --ros-args -r __ns:=/dg1 --params-file config/droop.yaml -p use_sim_time:=true

On every ``measurement`` (step k) it calls ``DroopController.make_step(v_dq, i_o_dq)`` and
publishes ``reference`` for the same step k (stamped t_k, channels
``step v_d v_q omega f p q p_filt q_filt``: the voltage reference [V], the frame speed
[rad/s] and frequency [Hz] of that step, and the instantaneous / filtered powers [W, var]
for the record). The lrmpc node of the DG (with ``wait_for_reference``) computes step k
only with the reference of step k and echoes ``f`` in its command, from which the plant
rotates the DG's frame over [t_k, t_k+1): the data flow of the in-process run (``run_inprocess``).

Parameters: the fields of :class:`droop_node.droop.DroopConfig` (config/droop.yaml), each
read-only with its unit; the core validates them together (its error names the key).
``run_id`` and ``model.*`` (the DG's nominal parameters, which bound the measurements
taken) as for the other per-DG nodes. A reference that is not finite is never sent.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from droop_node.droop import M_UNITS, N_UNITS, DroopConfig, DroopController
from lrmpc_ros.common import signals, topics
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.inbound import expected_frame, run_frame
from lrmpc_ros.ros_common import qos, wire
from lrmpc_ros.ros_common.node import (
    MeasurementInput,
    attach_reports,
    guard_clock,
    guarded,
    namespace_dg,
    run_node,
)
from lrmpc_ros.ros_common.params import (
    MODEL_PREFIX,
    ParameterError,
    ParamSpec,
    declare,
    declared_run_id,
    model_of,
    model_specs,
    run_id_spec,
)


def droop_specs() -> list[ParamSpec]:
    d = DroopConfig(m=0.6, n=0.5)
    ro = {"read_only": True}
    return [
        ParamSpec("m", 0.6, "frequency droop gain (in m_unit; 0 disables)", lo=0.0, hi=1e9, **ro),
        ParamSpec("n", 0.5, "voltage droop gain (in n_unit; 0 disables)", lo=0.0, hi=1e9, **ro),
        ParamSpec("m_unit", d.m_unit, "unit of m", choices=M_UNITS, **ro),
        ParamSpec("n_unit", d.n_unit, "unit of n", choices=N_UNITS, **ro),
        ParamSpec("f_n", d.f_n, "no-load frequency", "Hz", positive=True, **ro),
        ParamSpec(
            "V_n",
            0.0,
            "no-load d-axis voltage, dq peak phase (0: V_base sqrt(2/3))",
            "V",
            lo=0.0,
            hi=1e6,
            **ro,
        ),
        ParamSpec(
            "cutoff_hz",
            d.cutoff_hz,
            "cut-off of the first-order LPF on P and Q",
            "Hz",
            positive=True,
            **ro,
        ),
        ParamSpec("T_s", d.T_s, "sampling period", "s", positive=True, **ro),
        ParamSpec("S_base", d.S_base, "base power (unit conversions)", "VA", positive=True, **ro),
        ParamSpec("V_base", d.V_base, "base voltage, line-to-line rms", "V", positive=True, **ro),
        ParamSpec(
            "transformer_ratio",
            d.transformer_ratio,
            "transformer ratio LV/HV",
            "-",
            positive=True,
            **ro,
        ),
        ParamSpec(
            "p_init", d.p_init, "initial state of the P filter", "W", lo=-1e12, hi=1e12, **ro
        ),
        ParamSpec(
            "q_init", d.q_init, "initial state of the Q filter", "var", lo=-1e12, hi=1e12, **ro
        ),
        ParamSpec(
            "virtual_resistance_pu_per_m",
            d.virtual_resistance_pu_per_m,
            "virtual resistance per unit of m: R_v = this * m (per unit of V_base^2 / S_base)",
            "pu/m_unit",
            lo=0.0,
            hi=1e3,
            **ro,
        ),
        ParamSpec(
            "virtual_reactance_pu",
            d.virtual_reactance_pu,
            "virtual reactance",
            "pu",
            lo=0.0,
            hi=1e3,
            **ro,
        ),
        ParamSpec(
            "virtual_impedance_cutoff_hz",
            d.virtual_impedance_cutoff_hz,
            "LPF cut-off on i_o for the virtual impedance (0: the sample itself)",
            "Hz",
            lo=0.0,
            hi=1e6,
            **ro,
        ),
    ]


class DroopNode(Node):
    def __init__(self, **kwargs):
        super().__init__("droop", **kwargs)
        self.dg = namespace_dg(self)
        self._specs = [run_id_spec(), *model_specs(), *droop_specs()]
        p = declare(self, self._specs)
        self.run_id = declared_run_id(p)
        model = model_of(p)
        values = {
            k: (float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
            for k, v in p.items()
            if k != "run_id" and not k.startswith(MODEL_PREFIX)
        }
        try:
            self.config = DroopConfig.from_dict(values)
        except ValueError as exc:
            raise ParameterError(f"droop settings: {exc}") from None
        self.core = DroopController(self.config)
        self._next_k = 0
        self.counts = {"steps": 0, "invalid_outputs": 0, "step_us_max": 0.0}
        frame = run_frame(self.run_id, f"{self.dg}/dq")
        expect = expected_frame(self.run_id, f"{self.dg}/dq")
        self._input = MeasurementInput(self, SignalBounds.of(model), expect)
        self._writer = wire.JointStateSerializer(frame, signals.DROOP_REFERENCE_CHANNELS)
        self.pub = self.create_publisher(JointState, topics.REFERENCE, qos.LOCKSTEP)
        self.sub = self.create_subscription(
            JointState,
            topics.MEASUREMENT,
            guarded(self, self._on_measurement, "measurement"),
            qos.LOCKSTEP_IN,
            raw=True,
        )
        self.reports = attach_reports(
            self,
            self.dg,
            self._specs,
            inputs={"measurement": self.sub},
            counters=lambda: self.counts,
            run_id=self.run_id,
        )
        guard_clock(self)
        self.get_logger().info(
            f"droop for {self.dg} ready: m = {self.config.m} {self.config.m_unit}, "
            f"n = {self.config.n} {self.config.n_unit}, run '{self.run_id}'"
        )

    def _on_measurement(self, data: bytes) -> None:
        m = self._input.accept(data, self._next_k)
        if m is None:
            return
        t0 = time.perf_counter()
        d = self.core.make_step(m.v_dq, m.i_o_dq)
        self._next_k = m.k + 1
        values = signals.droop_reference_values(m.k, d)
        if not np.all(np.isfinite(values)):
            self.counts["invalid_outputs"] += 1  # never sent: the controller holds the last
            self.get_logger().error(f"step {m.k}: droop output {values} not sent")
            return
        self.pub.publish(self._writer.fill(m.t, values))
        self.counts["steps"] += 1
        self.counts["step_us_max"] = max(
            self.counts["step_us_max"], round(1e6 * (time.perf_counter() - t0), 1)
        )


def main(args=None) -> int:
    return run_node(DroopNode, args=args, name="droop")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
