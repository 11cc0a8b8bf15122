"""The orchestrator's own node: subscribes to what a RunCollection records and feeds it.

It also follows /diagnostics (every node's readiness and counters), announces the run's
id on /plant/run (latched: a DG started elsewhere with ``--only-dg`` learns it there),
publishes /plant/start (the run id: only this run's plant starts), and hands the raw
wire bytes of every topic its taps ask for to them (the rosbag2 writer of
``lrmpc-launch --record``).
"""

from __future__ import annotations

import time
from typing import Protocol

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from lrmpc_ros.apps.monitor.graph import import_message
from lrmpc_ros.apps.orchestrator.collection import RunCollection
from lrmpc_ros.apps.orchestrator.planning import DIAGNOSTIC_ARRAY, ROSOUT
from lrmpc_ros.common import topics
from lrmpc_ros.ros_common import qos


class Tap(Protocol):
    """Receives the run's traffic as it came off the wire (e.g. a rosbag2 writer).

    ``topics()``: (topic, 'pkg/msg/Type') of every topic to hand it, each subscribed raw
    (the serialized CDR bytes the publisher sent, never re-encoded); before the first
    message of a topic, ``add_topic`` gives the QoS profiles its publishers offer; then
    ``write`` each message with its receive time [ns, wall clock]. Of the topics the
    collection records (status and truth blocks, /plant/done, /diagnostics) only the
    messages it took are handed over (not another run's, not malformed ones). The
    caller that made the tap closes it (after adding the run's timing, say)."""

    def topics(self) -> list[tuple[str, str]]: ...

    def add_topic(self, topic: str, msgtype: str, offered_qos: list) -> None: ...

    def write(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None: ...

    def close(self) -> None: ...


def qos_for(topic: str):
    """The QoS to subscribe to ``topic`` with: compatible with what this project publishes
    it with, keep-all where one message must not be lost among many (ros_common.qos)."""
    if topic == topics.CLOCK:  # best effort as published, but deep: the recorder may lag
        return qos.CLOCK_RECORD
    if topic == ROSOUT:
        return qos.ROSOUT_IN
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
    """Feeds ``collection`` from the topics it records; ``matched()`` once each of them
    (and each topic a tap records) has a publisher; ``start()`` publishes /plant/start;
    ``announce``: the run's id on /plant/run (the orchestrator of the run)."""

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
        taps = list(taps)
        self.taps = [(tap, {t for t, _ in tap.topics()}) for tap in taps]
        tapped = {t: m for tap in taps for t, m in tap.topics()}
        self._offered: set[tuple[int, str]] = set()  # (tap, topic) told its publishers' QoS
        self.subs = [
            self._subscribe(t, m, record=True, raw=t in tapped) for t, m in collection.topics()
        ]
        diag = (topics.DIAGNOSTICS, DIAGNOSTIC_ARRAY)
        self.diag_sub = self._subscribe(*diag, record=True, raw=topics.DIAGNOSTICS in tapped)
        own = {t for t, _ in [*collection.topics(), diag]}
        self.tap_subs = [
            self._subscribe(t, m, record=False, raw=True) for t, m in tapped.items() if t not in own
        ]
        self.pub_start = self.create_publisher(String, topics.START, qos.LATCHED)
        self.run_id = collection.run_id or ""
        if announce and self.run_id:
            self.pub_run = self.create_publisher(String, topics.RUN, qos.LATCHED)
            self.pub_run.publish(String(data=self.run_id))

    def _subscribe(self, topic: str, msgtype: str, record: bool, raw: bool):
        """A subscription of ``topic``: into the collection (``record``) and, ``raw``,
        its wire bytes to the taps that record it (with ``record``: only what the
        collection took)."""
        cls = import_message(msgtype)
        add = self.collection.add
        if not raw:
            callback = lambda msg: add(topic, msg)  # noqa: E731
        elif record:

            def callback(data: bytes) -> None:
                try:
                    msg = deserialize_message(data, cls)
                except Exception:  # noqa: BLE001 - bytes that are no message: refused
                    self.collection.bad += 1
                    return
                if add(topic, msg):
                    self._tap(topic, msgtype, data)
        else:
            callback = lambda data: self._tap(topic, msgtype, data)  # noqa: E731
        return self.create_subscription(cls, topic, callback, qos_for(topic), raw=raw)

    def _tap(self, topic: str, msgtype: str, data: bytes) -> None:
        t_ns = time.time_ns()  # receive time, like ros2 bag record
        for tap, wanted in self.taps:
            if topic not in wanted:
                continue
            if (id(tap), topic) not in self._offered:
                self._offered.add((id(tap), topic))
                infos = self.get_publishers_info_by_topic(topic)
                tap.add_topic(topic, msgtype, [i.qos_profile for i in infos])
            tap.write(topic, msgtype, data, t_ns)

    def matched(self) -> bool:
        """Every recorded topic has a matched publisher (seen from this participant)."""
        return all(s.get_publisher_count() >= 1 for s in self.subs + self.tap_subs)

    def start(self) -> None:
        self.pub_start.publish(String(data=self.run_id))
