"""``lrmpc-report BAG``: summary.json, report.md and the figures of a run, from its rosbag2.

    lrmpc-report run.bag                      # -> run.bag-report/
    lrmpc-report run.bag --out results/x --no-figures

The bag (``lrmpc-monitor record`` or ``lrmpc-launch --record``) must hold
``/<dg>/controller_status`` and ``/<dg>/plant_truth`` of every DG and ``/plant/done``.
The RunRecord is built by the ROS orchestrator's own ``build_record`` from the same
messages it records live (here read back from the bag, deserialized by rosbags: no ROS
needed), so summary.json equals the live run's field by field (timing only if the bag
carries it).

The scenario, controller and seed come from the bag's run metadata (custom_data
``lrmpc_ros.run``, written by the recorder); ``--scenario/--controller/--seed`` fill in
or override them (without metadata the scenario name is taken from /plant/done).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

_DG = re.compile(r"^/(?P<dg>[A-Za-z0-9_]+)/(?P<kind>controller_status|plant_truth)$")
DONE = "/plant/done"
JOINT_STATE = "sensor_msgs/msg/JointState"


class BagCollector:
    """What ros_mode.build_record reads from its live collector, filled from a bag."""

    def __init__(self, dgs, n_steps: int):
        self.dgs = tuple(dgs)
        self.n_steps = int(n_steps)
        self.status_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.truth_msgs: dict[str, dict[int, Any]] = {dg: {} for dg in self.dgs}
        self.status_steps = dict.fromkeys(self.dgs, 0)
        self.truth_steps = dict.fromkeys(self.dgs, 0)
        self.done = None
        self.diag: dict[str, dict[str, str]] = {}

    def store(self, dg: str, kind: str, msg) -> None:
        """As the live collector stores a message: keyed by its first step."""
        n = _block_length(msg.name)
        if kind == "controller_status":
            self.status_msgs[dg][int(msg.position[0])] = msg
            self.status_steps[dg] += n
        else:
            self.truth_msgs[dg][int(msg.position[0])] = msg
            self.truth_steps[dg] += n

    def steps_recorded(self) -> int:
        return (
            min(min(self.status_steps[dg], self.truth_steps[dg]) for dg in self.dgs)
            if self.dgs
            else 0
        )

    def done_steps(self) -> int:
        if self.done is None:
            return self.n_steps
        vals = {kv.key: kv.value for kv in self.done.values}
        return int(vals.get("steps", self.n_steps))


def _block_length(names) -> int:
    """Steps in a row/block message (the leading ``k[i]``/``step[i]`` channels)."""
    from lrmpc_ros.common.codec import is_block

    if not names:
        return 0
    first = names[0]
    base = first[: first.index("[")] if "[" in first else first
    if not is_block(names, base):
        return 1
    return sum(1 for _ in _leading(names, base + "["))


def _leading(names, prefix: str):
    for n in names:
        if not n.startswith(prefix):
            return
        yield n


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

        from lrmpc_ros.apps.monitor.graph import import_message

        return deserialize_message(bytes(raw), import_message(msgtype))


def read_bag(path: str | Path) -> tuple[BagCollector, dict[str, Any], dict[str, int]]:
    """(collector, run metadata, message counts per topic) of a recorded run."""
    from rosbags.rosbag2 import Reader

    from lrmpc_ros.apps.monitor.record import jazzy_typestore, read_run_meta

    path = Path(path)
    meta = read_run_meta(path)
    ts = jazzy_typestore()
    counts: dict[str, int] = {}
    with Reader(path) as reader:
        dg_topics: dict[str, set[str]] = {}
        conns = []
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            m = _DG.match(c.topic)
            if m and c.msgtype == JOINT_STATE:
                dg_topics.setdefault(m.group("dg"), set()).add(m.group("kind"))
                conns.append(c)
            elif c.topic == DONE or c.topic == "/diagnostics":
                conns.append(c)
        dgs = meta.get("dgs") or sorted(
            dg for dg, kinds in dg_topics.items() if kinds == {"controller_status", "plant_truth"}
        )
        if not dgs:
            raise ValueError(
                f"{path}: no /<dg>/controller_status + /<dg>/plant_truth topics "
                f"(topics: {sorted(counts)})"
            )
        col = BagCollector(dgs, int(meta.get("n_steps", 0)))
        from_diag: dict[str, str] = {}
        for conn, _t, raw in reader.messages(connections=conns):
            msg = _deserialize(ts, raw, conn.msgtype)
            if conn.topic == DONE:
                col.done = msg
                continue
            if conn.topic == "/diagnostics":  # each lrmpc node's health carries its controller
                for st in msg.status:
                    if st.name.endswith("/lrmpc: health"):
                        vals = {kv.key: kv.value for kv in st.values}
                        if vals.get("controller"):
                            from_diag[st.name.split("/")[1]] = vals["controller"]
                continue
            m = _DG.match(conn.topic)
            dg = m.group("dg")
            if dg in col.status_msgs:
                col.store(dg, m.group("kind"), msg)
    if from_diag and not meta.get("controllers"):
        meta = {**meta, "controllers": from_diag}
    if not col.n_steps:
        col.n_steps = (
            col.done_steps() if col.done is not None else min(col.truth_steps.values(), default=0)
        )
    return col, meta, counts


def _scenario_ns(meta: dict[str, Any]):
    """A stand-in with the attributes run_meta reads, from the bag's metadata."""
    return SimpleNamespace(
        name=meta["scenario"],
        T_s=meta["T_s"],
        f_0=meta["f0"],
        thd_window=tuple(meta["thd_window_s"]),
        thd_max_order=meta["thd_max_order"],
        h_fine=meta["fine_dt"],
    )


def _controller_of(meta: dict[str, Any]) -> str | None:
    if meta.get("controller"):
        return str(meta["controller"])
    ctl = {v for v in (meta.get("controllers") or {}).values() if v}
    if len(ctl) == 1:
        return ctl.pop()
    if ctl:
        return "+".join(sorted(ctl))
    return None


def record_from_bag(
    path: str | Path,
    scenario: str | None = None,
    controller: str | None = None,
    seed: int | None = None,
):
    """(RunRecord, summary dict) of a recorded run."""
    from lrmpc_ros.apps.orchestrator.ros_mode import build_record
    from lrmpc_ros.apps.orchestrator.summary import summarize

    col, meta, counts = read_bag(path)
    if scenario is not None:
        from lrmpc_ros.apps.monitor.record import scenario_meta
        from plant_sim_node.scenario import load_scenario

        sc = load_scenario(scenario)
        meta = {**meta, **scenario_meta(sc)}
    elif "T_s" not in meta:
        name = col.done.hardware_id if col.done is not None else None
        if not name:
            raise ValueError(f"{path}: no run metadata and no /plant/done: give --scenario")
        from lrmpc_ros.apps.monitor.record import scenario_meta
        from plant_sim_node.scenario import load_scenario

        meta = {**meta, **scenario_meta(load_scenario(name))}
    ctl = controller or _controller_of(meta) or "unknown"
    sd = int(seed if seed is not None else (meta.get("seed") or 0))
    rec, info = build_record(col, _scenario_ns(meta), ctl, sd)
    complete = col.done is not None and col.steps_recorded() >= col.done_steps()
    status = "ok" if complete else "incomplete"
    timing = {k: float(v) for k, v in (meta.get("timing") or {}).items()}
    summary = summarize(rec, status=status, **timing)
    summary["bag"] = {
        "path": str(path),
        "messages": counts,
        "steps_recorded": info["steps_recorded"],
        "status_rows_missing": info["rows_missing"],
        "plant_done": col.done is not None,
    }
    return rec, summary


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lrmpc-report", description=__doc__.split("\n")[0].replace("``", "")
    )
    p.add_argument("bag", type=Path, help="rosbag2 directory (MCAP)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default BAG-report)")
    p.add_argument(
        "--scenario",
        default=None,
        help="scenario name or YAML (default: from the bag's run metadata)",
    )
    p.add_argument("--controller", default=None, help="controller name (default: from the bag)")
    p.add_argument("--seed", type=int, default=None, help="seed (default: from the bag)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from lrmpc_ros.apps.orchestrator.cli import print_summary, write_outputs

    bag = args.bag
    if not bag.exists():
        print(f"lrmpc-report: {bag}: no such bag", file=sys.stderr)
        return 2
    try:
        rec, summary = record_from_bag(bag, args.scenario, args.controller, args.seed)
    except (ValueError, FileNotFoundError) as exc:
        print(f"lrmpc-report: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - name the cause, as lrmpc-launch does
        print(
            f"lrmpc-report: could not build the record from {bag}: {type(exc).__name__}: {exc}",
            file=sys.stderr,
        )
        return 1
    out = args.out or bag.parent / f"{bag.name}-report"
    write_outputs(rec, summary, out, with_figures=not args.no_figures)
    print_summary(summary)
    if summary["status"] != "ok":
        print(
            f"  warning: the bag is incomplete ({summary['bag']['steps_recorded']} steps "
            f"recorded, /plant/done {'seen' if summary['bag']['plant_done'] else 'missing'})",
            file=sys.stderr,
        )
    print(f"  results in {out}/ (summary.json, report.md, figures)")
    return 0 if summary["status"] == "ok" else 1


if __name__ == "__main__":
    sys.exit(main())
