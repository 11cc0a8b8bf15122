"""A recorded run read back from its rosbag2 into a RunCollection (as recorded live).

The bag (``lrmpc-monitor record`` or ``lrmpc-launch --record``) must hold
``/<dg>/controller_status`` and ``/<dg>/plant_truth`` of every DG and ``/plant/done``;
``/plant/bus_truth`` and ``/diagnostics`` are read when present. Messages are decoded by
rosbags, so reading needs no ROS installation (rclpy only for the rare message rosbags
rejects, below).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lrmpc_ros.apps.monitor.graph import import_message
from lrmpc_ros.apps.monitor.record import jazzy_typestore, read_run_meta
from lrmpc_ros.apps.orchestrator.collection import JOINT_STATE, RunCollection
from lrmpc_ros.common import topics

#: per-DG topics a run needs in the bag
RUN_TOPICS = frozenset({topics.STATUS, topics.TRUTH})
LRMPC_HEALTH = "/lrmpc: health"


def read_bag(path: str | Path) -> tuple[RunCollection, dict[str, Any], dict[str, int]]:
    """(collection, run metadata, message counts per topic) of a recorded run. The DGs
    and the run length come from the metadata the recorder wrote, else from the bag; the
    controller of each DG (``meta['controllers']``), if missing, from its lrmpc node's
    health status on /diagnostics."""
    from rosbags.rosbag2 import Reader

    path = Path(path)
    meta = read_run_meta(path)
    ts = jazzy_typestore()
    counts: dict[str, int] = {}
    with Reader(path) as reader:
        kinds: dict[str, set[str]] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            split = topics.split_dg_topic(c.topic)
            if split is not None and c.msgtype == JOINT_STATE:
                kinds.setdefault(split[0], set()).add(split[1])
        dgs = meta.get("dgs") or sorted(dg for dg, k in kinds.items() if RUN_TOPICS <= k)
        if not dgs:
            raise ValueError(
                f"{path}: no /<dg>/controller_status + /<dg>/plant_truth topics "
                f"(topics: {sorted(counts)})"
            )
        col = RunCollection(dgs, int(meta.get("n_steps", 0)), bus_truth=topics.BUS_TRUTH in counts)
        wanted = {t for t, _ in col.topics()} | {topics.DIAGNOSTICS}
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _t, raw in reader.messages(connections=conns):
            col.add(conn.topic, _deserialize(ts, raw, conn.msgtype))
    if not col.n_steps:
        col.n_steps = (
            col.done_steps() if col.done is not None else min(col.truth_steps.values(), default=0)
        )
    controllers = {
        name.split("/")[1]: vals["controller"]
        for name, vals in col.diag.items()
        if name.endswith(LRMPC_HEALTH) and vals.get("controller")
    }
    if controllers and not meta.get("controllers"):
        meta = {**meta, "controllers": controllers}
    return col, meta, counts


def _deserialize(ts, raw: bytes, msgtype: str):
    """rosbags' decoder (no ROS needed); rclpy's for data it finds too long.

    rosbags rejects more than 3 trailing bytes, and rclpy's ``serialize_message`` pads
    some messages by more (a JointState with empty arrays: 8); what was recorded off the
    wire is always exact.
    """
    from rosbags.serde import SerdeError

    try:
        return ts.deserialize_cdr(raw, msgtype)
    except SerdeError:
        from rclpy.serialization import deserialize_message

        return deserialize_message(bytes(raw), import_message(msgtype))
