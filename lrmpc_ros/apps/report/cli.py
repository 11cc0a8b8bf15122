"""``lrmpc-report BAG``: summary.json, report.md and the figures of a run, from its rosbag2.

    lrmpc-report run.bag                      # -> run.bag-report/
    lrmpc-report run.bag --out results/x --no-figures

The bag (``lrmpc-monitor record`` or ``lrmpc-launch --record``) must hold
``/<dg>/controller_status`` and ``/<dg>/plant_truth`` of every DG and ``/plant/done``.
The RunRecord is rebuilt by the ROS orchestrator's own ``build_record`` from a
RunCollection of the same messages it records live (here read back from the bag by
:mod:`bag`), so summary.json equals the live run's field by field (timing only if the
bag carries it).

The scenario, controller and seed come from the bag's run metadata (custom_data
``lrmpc_ros.run``, written by the recorder); ``--scenario/--controller/--seed`` fill in
or override them (without metadata the scenario name is taken from /plant/done).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from lrmpc_ros.apps.monitor.record import scenario_meta
from lrmpc_ros.apps.orchestrator.latency import add_command_latency
from lrmpc_ros.apps.orchestrator.rebuild import build_record
from lrmpc_ros.apps.report.bag import read_bag
from lrmpc_ros.apps.results.outputs import print_summary, write_outputs
from lrmpc_ros.apps.results.summary import summarize
from plant_sim_node.scenario import load_scenario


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
    col, meta, counts = read_bag(path)
    if scenario is not None:
        sc = load_scenario(scenario)
        meta = {**meta, **scenario_meta(sc)}
    elif "T_s" not in meta:
        name = col.done.hardware_id if col.done is not None else None
        if not name:
            raise ValueError(f"{path}: no run metadata and no /plant/done: give --scenario")
        meta = {**meta, **scenario_meta(load_scenario(name))}
    ctl = controller or _controller_of(meta) or "unknown"
    sd = int(seed if seed is not None else (meta.get("seed") or 0))
    rec, info = build_record(col, _scenario_ns(meta), ctl, sd)
    status = "ok" if col.complete() else "incomplete"
    timing = {k: float(v) for k, v in (meta.get("timing") or {}).items()}
    summary = summarize(rec, status=status, **timing)
    add_command_latency(summary, col.done_values())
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
