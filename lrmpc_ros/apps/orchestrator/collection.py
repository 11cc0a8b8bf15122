"""One run's recorded traffic, ROS-free: what a RunRecord is rebuilt from.

Per DG the ``/<dg>/controller_status`` and ``/<dg>/plant_truth`` blocks (keyed by the
step of their first row), in a network run the ``/plant/bus_truth`` blocks, the plant's
``/plant/done`` and the last ``/diagnostics`` status of every node. Three feeders call
the same :meth:`RunCollection.add` with (topic, message): the live collector node
(collector_node.py), lrmpc-report's bag reader and the test harness. Messages are taken
as they come, duck-typed (rclpy or rosbags objects alike): a JointState needs ``name``
and ``position``, a DiagnosticStatus ``values`` (``key``, ``value``), a DiagnosticArray
``status``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lrmpc_ros.common import codec, topics

JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"


class RunCollection:
    """The recorded messages of one run and how far they cover it.

    ``status=False``: no controller publishes (a test without controller nodes); the run
    is then complete on the plant's truth alone.
    """

    def __init__(self, dgs, n_steps: int, bus_truth: bool = False, status: bool = True):
        self.dgs = tuple(dgs)
        self.n_steps = int(n_steps)
        self.bus_truth = bool(bus_truth)
        self.status = bool(status)
        self.status_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.truth_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.bus_msgs: dict[int, Any] = {}
        self.status_steps = dict.fromkeys(self.dgs, 0)
        self.truth_steps = dict.fromkeys(self.dgs, 0)
        self.bus_steps = 0
        self.done: Any = None
        #: node (or health status) name -> its last values, plus ``_message``
        self.diag: dict[str, dict[str, str]] = {}
        self._by_topic = {}
        for dg in self.dgs:
            self._by_topic[topics.dg_topic(dg, topics.TRUTH)] = (self.truth_msgs[dg], dg)
            if self.status:
                self._by_topic[topics.dg_topic(dg, topics.STATUS)] = (self.status_msgs[dg], dg)
        if self.bus_truth:
            self._by_topic[topics.BUS_TRUTH] = (self.bus_msgs, None)

    # ---- feeding ----------------------------------------------------------------------
    def topics(self) -> list[tuple[str, str]]:
        """(topic, type) of every topic this collection records (not /diagnostics)."""
        return [(t, JOINT_STATE) for t in self._by_topic] + [(topics.DONE, DIAGNOSTIC_STATUS)]

    def add(self, topic: str, msg) -> None:
        """Take one message of ``topic``; topics it does not record are ignored."""
        if topic == topics.DONE:
            self.done = msg
        elif topic == topics.DIAGNOSTICS:
            for st in msg.status:
                self.add_diagnostic(st.name, st.message, {kv.key: kv.value for kv in st.values})
        elif topic in self._by_topic:
            store, dg = self._by_topic[topic]
            store[int(msg.position[0])] = msg
            n = codec.block_length(msg.name)
            if store is self.bus_msgs:
                self.bus_steps += n
            elif store is self.truth_msgs[dg]:
                self.truth_steps[dg] += n
            else:
                self.status_steps[dg] += n

    def add_diagnostic(self, name: str, message: str, values: dict[str, str]) -> None:
        self.diag[name] = dict(values, _message=message)

    # ---- reading ----------------------------------------------------------------------
    def is_ready(self, node: str) -> bool:
        """``node`` reported ``ready`` (its subscriptions matched) on /diagnostics."""
        return self.diag.get(node, {}).get("ready") == "true"

    def done_values(self) -> dict[str, str]:
        """The values of /plant/done (empty before it came)."""
        return {kv.key: kv.value for kv in self.done.values} if self.done is not None else {}

    def done_steps(self) -> int:
        """Steps the plant ran (/plant/done), else the scenario's."""
        return int(self.done_values().get("steps", self.n_steps))

    def steps_recorded(self) -> int:
        """Steps of which every recorded topic has arrived (counted, not checked in order)."""
        counts = list(self.truth_steps.values())
        if self.status:
            counts += self.status_steps.values()
        if self.bus_truth:
            counts.append(self.bus_steps)
        return min(counts) if self.dgs else 0

    def complete(self) -> bool:
        return self.done is not None and self.steps_recorded() >= self.done_steps()

    def status_rows(self, dg: str) -> list[dict[str, Any]]:
        """``dg``'s controller status rows, in step order of the blocks."""
        return _rows(self.status_msgs[dg])

    def truth_rows(self, dg: str) -> list[dict[str, Any]]:
        """``dg``'s plant truth rows, in step order of the blocks."""
        return _rows(self.truth_msgs[dg])

    def bus_rows(self) -> list[dict[str, Any]]:
        """The per-bus truth rows of a network run, in step order of the blocks."""
        return _rows(self.bus_msgs)


def _rows(blocks: dict[int, Any]) -> list[dict[str, Any]]:
    row_codec = codec.RowCodec()
    return [
        row
        for _, msg in sorted(blocks.items())
        for row in codec.unstack_rows(
            row_codec.decode(msg.name, np.asarray(msg.position, dtype=np.float64))
        )
    ]
