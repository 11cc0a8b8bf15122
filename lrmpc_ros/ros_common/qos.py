"""QoS profiles of every topic of the ROS mode, chosen on purpose (see docs/ros.md).

* ``LOCKSTEP``: measurement, GP estimate, command. Reliable (a lost sample would stall the
  lockstep until the timeout and change the trajectory), transient-local (a reader that
  matches the writer a moment late, at start-up, still gets the samples published before:
  discovery order can never lose step 0), keep-last 100. In lockstep at most one or two
  samples per DG are outstanding, so 100 is ample; in free-running mode it lets a slow
  reader fall behind by 25 ms of simulated time before it loses data.
* ``LOCKSTEP_IN``: the subscriptions of those topics. The same, but keep-all: a reader's
  history is shared by every writer of the topic, so with keep-last a flood of messages
  from anyone on the domain (refused one by one) would push a genuine sample out before
  the node takes it. Keep-all with reliable delivery never drops a sample the reader has
  accepted; when the reader's resource limit is reached the writers re-send later.
  (History depth is not part of QoS matching: the writers keep their keep-last 100.)
* ``RECORD``: controller status rows and plant truth. The orchestrator records them and
  the plant never waits for it, so the writer's history is what absorbs a slow recorder:
  reliable, transient-local, keep-last 400 blocks (of 10 steps: one second of simulated
  time; at the fastest loop measured here, 0.17 x real time, about 6 s of wall time a
  recorder may stall). A transient-local writer keeps its last ``depth`` samples whether
  or not they are acknowledged, so the depth is memory: measured blocks of 22.8 kB
  (plant_truth) and 8.8 kB (controller_status) take 9 + 3.5 MB per DG at 400 (the former
  4000, 10 s of simulated time, took 91 + 35 MB per DG, 1 GB with eight DGs). The
  orchestrator checks that every step arrived; it subscribes with ``RECORD_IN``, keep-all
  (a flood from elsewhere must not push a block out).
* ``LATCHED``: start trigger, done signal, run announcement: reliable, transient-local,
  depth 1, so a late subscriber still sees the last value (like a latched topic in ROS 1).
  ``LATCHED_IN``, its subscriptions: keep-all, for the reason of ``LOCKSTEP_IN`` (one
  message that counts among many refused ones must not be pushed out).
* ``REFERENCE``: the controller's reference subscription: reliable, volatile, depth 10, so
  it matches any reliable publisher (a transient-local reader would refuse a volatile
  writer, e.g. ``ros2 topic pub`` with default QoS).
* ``CLOCK``: /clock, the profile rclpy's TimeSource subscribes with (best effort, depth 1):
  only the newest time matters. ``CLOCK_RECORD``: the recorder's (``--record``), best
  effort as it is published but keep-all, so a busy recorder does not drop ticks itself.
* ``ROSOUT_IN``: the recorder's /rosout subscription: reliable, volatile (the nodes' log
  from the moment it subscribes, not their history), keep-all.
* ``DIAGNOSTICS``: /diagnostics, reliable, volatile, depth 10 (diagnostic_updater's).
  ``DIAGNOSTICS_IN``: the orchestrator's subscription, keep-all (its readiness and
  heartbeat checks must see every node's report, however many others come).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOCKSTEP_DEPTH = 100
RECORD_DEPTH = 400

LOCKSTEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=LOCKSTEP_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

LOCKSTEP_IN = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

RECORD = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=RECORD_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

RECORD_IN = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

LATCHED_IN = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

REFERENCE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

CLOCK_RECORD = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)

ROSOUT_IN = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

DIAGNOSTICS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

DIAGNOSTICS_IN = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
