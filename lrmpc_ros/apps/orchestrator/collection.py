"""One run's recorded traffic, ROS-free: what a RunRecord is rebuilt from.

Per DG the ``/<dg>/controller_status`` and ``/<dg>/plant_truth`` blocks (keyed by the
step of their first row), in a network run the ``/plant/bus_truth`` blocks, the plant's
``/plant/done`` and the last ``/diagnostics`` status of every node. Three feeders call
the same :meth:`RunCollection.add` with (topic, message): the live collector node
(collector_node.py), lrmpc-report's bag reader and the test harness. Messages are taken
as they come, duck-typed (rclpy or rosbags objects alike): a JointState needs ``name``,
``position`` (and ``header.frame_id`` when a run id is given), a DiagnosticStatus
``values`` (``key``, ``value``), a DiagnosticArray ``status``.

With a ``run_id`` (the live run) only that run's messages are taken: blocks whose frame
is the run's (``<run_id>/<dg>/dq``, ``<run_id>/common/dq``), a /plant/done and
/diagnostics statuses whose ``run_id`` value is the run's; the others are counted in
``foreign``. A message that cannot be a block of the topic's rows (they decode into rows
with the topic's keys, their steps are increasing integers within the run) or a done
message whose step count is not the scenario's (the plant sends it after its last step;
from a bag, any count within the run) is counted in ``bad``; the first block of a step
stays. Nothing a message holds can stop the collection.

Coverage (:meth:`steps_recorded`) counts, per DG, the steps with a truth row and the
steps with a status row or that the plant's truth marks ``missed`` for that DG (the
controller never answered them: a missed step is counted, not fatal).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lrmpc_ros.common import codec, topics
from lrmpc_ros.common.inbound import run_frame

JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
#: per recorded topic: the key of its rows' step, and the keys every block must have
STATUS_KEYS = ("k", ("k", "t", "u", "status"))
TRUTH_KEYS = ("step", ("step", "t", "x", "u_applied", "missed", "t_fine", "v_abc"))
BUS_KEYS = ("step", ("step", "t"))


class RunCollection:
    """The recorded messages of one run and how far they cover it.

    ``status=False``: no controller publishes (a test without controller nodes); the run
    is then complete on the plant's truth alone. ``run_id``: take only this run's
    messages (None: every message, e.g. from a bag).
    """

    def __init__(
        self,
        dgs,
        n_steps: int,
        bus_truth: bool = False,
        status: bool = True,
        run_id: str | None = None,
    ):
        self.dgs = tuple(dgs)
        self.n_steps = int(n_steps)
        self.bus_truth = bool(bus_truth)
        self.status = bool(status)
        self.run_id = run_id
        self.status_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.truth_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.bus_msgs: dict[int, Any] = {}
        self.done: Any = None
        #: node (or health status) name -> its last values, plus ``_message``
        self.diag: dict[str, dict[str, str]] = {}
        #: node (or health status) name -> when its last status came (monotonic s)
        self.seen_at: dict[str, float] = {}
        self.foreign = 0
        self.bad = 0
        # the steps the blocks of each store hold (their first n values); missed steps per DG
        self._covered: dict[int, set[int]] = {}
        self._missed: dict[str, set[int]] = {dg: set() for dg in self.dgs}
        self._row_codec = codec.RowCodec()
        self._by_topic: dict[str, tuple[dict[int, Any], str | None, str, tuple]] = {}
        for dg in self.dgs:
            frame = f"{dg}/dq"
            truth = (self.truth_msgs[dg], dg, frame, TRUTH_KEYS)
            self._by_topic[topics.dg_topic(dg, topics.TRUTH)] = truth
            if self.status:
                status = (self.status_msgs[dg], dg, frame, STATUS_KEYS)
                self._by_topic[topics.dg_topic(dg, topics.STATUS)] = status
        if self.bus_truth:
            self._by_topic[topics.BUS_TRUTH] = (self.bus_msgs, None, "common/dq", BUS_KEYS)
        for store, *_ in self._by_topic.values():
            self._covered[id(store)] = set()

    # ---- feeding ----------------------------------------------------------------------
    def topics(self) -> list[tuple[str, str]]:
        """(topic, type) of every topic this collection records (not /diagnostics)."""
        return [(t, JOINT_STATE) for t in self._by_topic] + [(topics.DONE, DIAGNOSTIC_STATUS)]

    def add(self, topic: str, msg) -> bool:
        """Take one message of ``topic`` (topics it does not record are ignored); False if
        it was refused (another run's, or malformed)."""
        if topic == topics.DONE:
            return self._add_done(msg)
        if topic == topics.DIAGNOSTICS:
            taken = [self._add_status(st) for st in getattr(msg, "status", ())]
            return all(taken)
        if topic in self._by_topic:
            return self._add_block(topic, msg)
        return False

    def _ours(self, run_id: str | None) -> bool:
        if self.run_id is None or run_id == self.run_id:
            return True
        self.foreign += 1
        return False

    def _add_done(self, msg) -> bool:
        values = _key_values(msg)
        if values is None or not self._ours(values.get("run_id")):
            self.bad += values is None
            return False
        try:
            steps = int(values.get("steps", ""))
        except ValueError:
            steps = -1
        if not self._plausible_done(steps):
            self.bad += 1
            return False
        self.done = msg
        return True

    def _plausible_done(self, steps: int) -> bool:
        """A live run's plant sends /plant/done after its last step: with the scenario's
        step count; read from a bag (no run id), any count within the run."""
        if self.run_id is not None and self.n_steps > 0:
            return steps == self.n_steps
        return 0 <= steps and (self.n_steps <= 0 or steps <= self.n_steps)

    def _add_status(self, st) -> bool:
        values = _key_values(st)
        if values is None or not self._ours(values.get("run_id")):
            self.bad += values is None
            return False
        name = str(st.name)
        self.add_diagnostic(name, str(st.message), values)
        self.seen_at[name] = time.monotonic()
        return True

    def _add_block(self, topic: str, msg) -> bool:
        store, dg, frame, (step_key, required) = self._by_topic[topic]
        if self.run_id is not None and msg.header.frame_id != run_frame(self.run_id, frame):
            self.foreign += 1
            return False
        steps = self._block_steps(msg, step_key, required)
        if steps is None:
            self.bad += 1
            return False
        k0 = int(steps[0])
        if k0 in store:  # the first block of a step stays
            return True
        store[k0] = msg
        self._covered[id(store)].update(steps.tolist())
        if dg is not None and store is self.truth_msgs[dg]:
            self._missed[dg].update(_missed_steps(list(msg.name), msg.position, steps))
        return True

    def _block_steps(self, msg, step_key: str, required) -> np.ndarray | None:
        """The steps of a block of rows (``step_key[j]``), None unless it decodes into
        rows with every ``required`` key, steps increasing integers within the run."""
        try:
            names = list(msg.name)
            values = np.asarray(msg.position, dtype=np.float64)
            if values.shape != (len(names),):
                return None
            block = self._row_codec.decode(names, values)
            steps = np.asarray(block[step_key], dtype=np.float64)
            n = steps.size
            ok = n > 0 and steps.shape == (n,) and all(k in block for k in required)
            ok = ok and all(np.ndim(block[k]) >= 1 and len(block[k]) == n for k in required)
        except (ValueError, TypeError, KeyError, IndexError):
            return None
        if not (ok and _integer_steps(steps, self.n_steps)):
            return None
        return steps.astype(np.int64)

    def add_diagnostic(self, name: str, message: str, values: dict[str, str]) -> None:
        self.diag[name] = dict(values, _message=message)

    # ---- reading ----------------------------------------------------------------------
    def is_ready(self, node: str) -> bool:
        """``node`` reported ``ready`` (its subscriptions matched) on /diagnostics."""
        return self.diag.get(node, {}).get("ready") == "true"

    def done_values(self) -> dict[str, str]:
        """The values of /plant/done (empty before it came)."""
        return {} if self.done is None else _key_values(self.done) or {}

    def done_steps(self) -> int:
        """Steps the plant ran (/plant/done), else the scenario's."""
        return int(self.done_values().get("steps", self.n_steps))

    def steps_recorded(self) -> int:
        """Steps of which every recorded topic has arrived, per DG (a status row may stand
        missing for a step the plant marks missed): the least over the DGs."""
        counts = []
        for dg in self.dgs:
            counts.append(len(self._covered[id(self.truth_msgs[dg])]))
            if self.status:
                status = self._covered[id(self.status_msgs[dg])]
                counts.append(len(status) + len(self._missed[dg] - status))
        if self.bus_truth:
            counts.append(len(self._covered[id(self.bus_msgs)]))
        return min(counts) if self.dgs else 0

    @property
    def truth_steps(self) -> dict[str, int]:
        """Per DG the steps its truth blocks hold."""
        return {dg: len(self._covered[id(self.truth_msgs[dg])]) for dg in self.dgs}

    @property
    def status_steps(self) -> dict[str, int]:
        """Per DG the steps its status blocks hold (none without controllers)."""
        return {dg: len(self._covered.get(id(self.status_msgs[dg]), ())) for dg in self.dgs}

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


def _key_values(msg) -> dict[str, str] | None:
    """The key/value pairs of a DiagnosticStatus (None if it has none to read)."""
    try:
        return {str(kv.key): str(kv.value) for kv in msg.values}
    except (AttributeError, TypeError):
        return None


def _integer_steps(steps: np.ndarray, n_steps: int) -> bool:
    """Steps of a block: increasing integers in [0, n_steps) (n_steps <= 0: not known)."""
    upper = n_steps if n_steps > 0 else 2**53
    return bool(
        np.all((steps >= 0) & (steps < upper) & (steps == np.floor(steps)))
        and np.all(np.diff(steps) > 0)
    )


def _missed_steps(names: list[str], values, steps: np.ndarray) -> list[int]:
    """The steps of a truth block whose ``missed[j]`` channel (RowCodec: one run of
    channels ``missed[0]`` .. ``missed[n-1]``) is set; none if the block has no such run."""
    n = steps.size
    try:
        i0 = names.index("missed[0]")
    except ValueError:
        return []
    if names[i0 : i0 + n] != [f"missed[{j}]" for j in range(n)]:
        return []
    flags = np.asarray(values[i0 : i0 + n], dtype=np.float64)
    return [int(k) for k, m in zip(steps, flags, strict=True) if m != 0.0]


def _rows(blocks: dict[int, Any]) -> list[dict[str, Any]]:
    row_codec = codec.RowCodec()
    return [
        row
        for _, msg in sorted(blocks.items())
        for row in codec.unstack_rows(
            row_codec.decode(msg.name, np.asarray(msg.position, dtype=np.float64))
        )
    ]
