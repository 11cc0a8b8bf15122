"""``gp_estimator`` node: one DG's GP load-current estimator as a thin ROS adapter.

    gp_estimator --ros-args -r __ns:=/dg1 --params-file config/gp_estimator.yaml

On every ``measurement`` (step k) it calls ``GPLoadEstimator.make_step(k, i_o)`` and publishes
the prediction on ``gp_estimate`` stamped with the step it is FOR (k+1, t_k + T_s): the
controller uses it at k+1, so the estimator never sits on the control path. The
prediction travels in the fixed channel layout of :mod:`lrmpc_ros.nodes.estimate_codec`
(mean (H,2) [A], var (H,2) [A^2], radius (H,2) [A], dmu (2,) [A], the flags, the
hyperparameters), which the controller node rebuilds value for value.

Parameters: ``run_id``, ``model.*`` (the DG's nominal parameters: its sampling period
``model.T_s`` is the GP's ``T_s`` and the estimate's stamp t_k + T_s; its ratings bound
the measurements taken), and every GPConfig field of the params file, read-only.
"""

from __future__ import annotations

import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState

from lrmpc_ros.common import topics
from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.inbound import expected_frame, run_frame
from lrmpc_ros.control.factory import make_estimator
from lrmpc_ros.nodes.estimate_codec import EstimateEncoder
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
    declare,
    declare_core_overrides,
    declared_run_id,
    model_of,
    model_specs,
    run_id_spec,
)


class GPEstimatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("gp_estimator", **kwargs)
        self.dg = namespace_dg(self)
        self._specs = [run_id_spec(), *model_specs()]
        p = declare(self, self._specs)
        self.run_id = declared_run_id(p)
        model = model_of(p)
        self.T_s = model.T_s
        self._core = declare_core_overrides(self, set(p), (MODEL_PREFIX,), "GP")
        self.estimator = make_estimator({**self._core, "T_s": self.T_s})
        self._next_k = 0
        self.counts = {"steps": 0, "step_us_mean": 0.0, "step_us_max": 0.0}
        frame = run_frame(self.run_id, f"{self.dg}/dq")
        expect = expected_frame(self.run_id, f"{self.dg}/dq")
        self._input = MeasurementInput(self, SignalBounds.of(model), expect)
        self._busy = 0.0
        self._writer = wire.JointStateSerializer(frame)
        self._encoder = EstimateEncoder()
        self.pub = self.create_publisher(JointState, topics.ESTIMATE, qos.LOCKSTEP)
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
            fixed=self._core,
            run_id=self.run_id,
        )
        guard_clock(self)
        self.get_logger().info(f"GP estimator for {self.dg} ready, run '{self.run_id}'")

    def _on_measurement(self, data: bytes) -> None:
        m = self._input.accept(data, self._next_k)
        if m is None:
            return
        t0 = time.perf_counter()
        est = self.estimator.make_step(m.k, m.i_o_dq)
        self._next_k = m.k + 1
        names, values = self._encoder.encode(m.k + 1, est)
        self.pub.publish(self._writer.fill(m.t + self.T_s, values, names))
        dt = time.perf_counter() - t0
        c = self.counts
        c["steps"] += 1
        self._busy += dt
        c["step_us_mean"] = round(1e6 * self._busy / c["steps"], 1)
        c["step_us_max"] = max(c["step_us_max"], round(1e6 * dt, 1))

    def destroy_node(self):
        close = getattr(self.estimator, "close", None)
        if callable(close):
            close()
        return super().destroy_node()


def main(args=None) -> int:
    return run_node(GPEstimatorNode, args=args, name="gp_estimator")


if __name__ == "__main__":
    sys.exit(main(sys.argv))
