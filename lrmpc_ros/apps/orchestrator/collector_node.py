"""The orchestrator's own node: subscribes to what a RunCollection records and feeds it.

It also follows /diagnostics (every node's readiness and counters), announces the run's
id on /plant/run (latched: a DG started elsewhere with ``--only-dg`` learns it there),
publishes /plant/start (the run id: only this run's plant starts), and hands every
message the collection took, serialized, to the taps (e.g. the rosbag2 writer of
``lrmpc-launch --record``).
"""

from __future__ import annotations

import time
from typing import Protocol

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from lrmpc_ros.apps.monitor.graph import import_message
from lrmpc_ros.apps.orchestrator.collection import RunCollection
from lrmpc_ros.common import topics
from lrmpc_ros.ros_common import qos


class Tap(Protocol):
    """Receives recorded traffic (e.g. a rosbag2 writer): topic, type name, CDR bytes and
    the receive time [ns, wall clock]. It gets the collection's topics plus the extra
    ``topics()`` it asks for, subscribed raw. The caller that made the tap closes it
    (after adding the run's timing, say)."""

    def topics(self) -> list[tuple[str, str]]: ...  # extra (topic, 'pkg/msg/Type') to subscribe

    def write(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None: ...

    def close(self) -> None: ...


def qos_for(topic: str):
    """The QoS to subscribe to ``topic`` with: compatible with what this project publishes
    it with, keep-all where one message must not be lost among many (ros_common.qos)."""
    if topic == topics.CLOCK:
        return qos.CLOCK
    if topic == topics.DIAGNOSTICS:
        return qos.DIAGNOSTICS_IN
    if topic in (topics.START, topics.DONE, topics.RUN):
        return qos.LATCHED_IN
    split = topics.split_dg_topic(topic)
    if split is not None and split[1] == topics.REFERENCE:
        return qos.REFERENCE
    if split is not None and split[1] in (topics.MEASUREMENT, topics.COMMAND, topics.ESTIMATE):
        return qos.LOCKSTEP_IN
    return qos.RECORD_IN


class CollectorNode(Node):
    """Feeds ``collection`` from the topics it records; ``matched()`` once each of them has
    a publisher; ``start()`` publishes /plant/start; ``announce``: the run's id on
    /plant/run (the orchestrator of the run)."""

    def __init__(
        self,
        collection: RunCollection,
        context=None,
        taps=(),
        name: str = "lrmpc_orchestrator",
        announce: bool = False,
    ):
        super().__init__(name, context=context)
        self.collection = collection
        self.taps = list(taps)
        self.subs = [
            self.create_subscription(
                import_message(msgtype),
                topic,
                lambda msg, topic=topic, msgtype=msgtype: self._record(topic, msgtype, msg),
                qos_for(topic),
            )
            for topic, msgtype in collection.topics()
        ]
        self.create_subscription(
            DiagnosticArray,
            topics.DIAGNOSTICS,
            lambda msg: collection.add(topics.DIAGNOSTICS, msg),
            qos.DIAGNOSTICS_IN,
        )
        self.pub_start = self.create_publisher(String, topics.START, qos.LATCHED)
        self.run_id = collection.run_id or ""
        if announce and self.run_id:
            self.pub_run = self.create_publisher(String, topics.RUN, qos.LATCHED)
            self.pub_run.publish(String(data=self.run_id))
        for tap in self.taps:  # extra topics a tap wants, raw (serialized) as they come
            for topic, msgtype in tap.topics():
                self.create_subscription(
                    import_message(msgtype),
                    topic,
                    lambda data, topic=topic, msgtype=msgtype, tap=tap: tap.write(
                        topic, msgtype, data, time.time_ns()
                    ),
                    qos_for(topic),
                    raw=True,
                )

    def _record(self, topic: str, msgtype: str, msg) -> None:
        if not self.collection.add(topic, msg):  # another run's, or malformed
            return
        if self.taps:  # from this (matched, latched) reader: a late raw reader can miss it
            data = serialize_message(msg)
            t_ns = time.time_ns()  # receive time, like ros2 bag record
            for tap in self.taps:
                tap.write(topic, msgtype, data, t_ns)

    def matched(self) -> bool:
        """Every recorded topic has a matched publisher (seen from this participant)."""
        return all(s.get_publisher_count() >= 1 for s in self.subs)

    def start(self) -> None:
        self.pub_start.publish(String(data=self.run_id))
