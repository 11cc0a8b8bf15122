"""The ``--mode ros`` part of lrmpc-launch: its options, and the branch that runs it.

Importing this module needs no ROS; :func:`main_ros` imports the ROS run (ros_mode.py)
and says so clearly where rclpy is missing.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.monitor.record import BagTap
from lrmpc_ros.apps.orchestrator.latency import add_command_latency, print_command_latency
from lrmpc_ros.apps.orchestrator.planning import (
    DEFAULT_DOMAIN_ID,
    RosOptions,
    default_domain_id,
    new_run_id,
    run_topics,
)
from lrmpc_ros.apps.orchestrator.processes import default_interface_address
from lrmpc_ros.apps.results.outputs import print_summary, write_outputs
from lrmpc_ros.apps.results.record import run_meta
from lrmpc_ros.apps.results.summary import exit_code, summarize
from lrmpc_ros.common.inbound import check_run_id


def add_ros_arguments(p) -> None:
    g = p.add_argument_group("ROS mode (--mode ros)")
    g.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help=f"ROS_DOMAIN_ID of the run (default: $ROS_DOMAIN_ID or {DEFAULT_DOMAIN_ID})",
    )
    g.add_argument(
        "--discovery",
        choices=("localhost", "subnet"),
        default="localhost",
        help="DDS discovery range of every node: localhost (default: every socket on "
        "127.0.0.1, config/dds/localhost.xml) or subnet (opt-in: UDP on one interface, "
        "--interface, config/dds/subnet.xml; nodes on other machines of the subnet can "
        "join, e.g. to monitor)",
    )
    g.add_argument(
        "--interface",
        default=None,
        metavar="ADDRESS",
        help="--discovery subnet: IPv4 address of the interface DDS uses "
        "(default: the default route's)",
    )
    g.add_argument(
        "--run-id",
        default=None,
        help="identity of the run (default: a new random one; --only-dg: the one its "
        "orchestrator announces). Every node takes only messages of its run",
    )
    g.add_argument(
        "--plant-mode",
        choices=("lockstep", "free"),
        default="lockstep",
        help="lockstep (default, deterministic): the plant waits for every command; "
        "free: the plant runs on a wall timer at --real-time-factor",
    )
    g.add_argument(
        "--real-time-factor",
        type=float,
        default=0.1,
        help="free mode: simulated seconds per wall second",
    )
    g.add_argument(
        "--command-timeout",
        type=float,
        default=5.0,
        help="lockstep: seconds the plant waits for a step's commands before "
        "holding the previous ones (counted as missed steps)",
    )
    g.add_argument(
        "--estimate-timeout",
        type=float,
        default=1.0,
        help="seconds a controller waits for its GP estimate before computing without it (flagged)",
    )
    g.add_argument(
        "--startup-timeout",
        type=float,
        default=120.0,
        help="seconds to wait for every node to be up and matched",
    )
    g.add_argument(
        "--record",
        nargs="?",
        const="",
        default=None,
        metavar="BAG",
        help="also write a rosbag2 (MCAP, zstd chunks) of every topic of the run: the "
        "bytes as they came off the wire, each topic with the QoS its publishers offer; "
        "readable by ros2 bag, Foxglove, PlotJuggler, rosbags, mcap-ros2-support and "
        "lrmpc-report (default path: OUT/bag)",
    )
    g.add_argument(
        "--external-dgs",
        default="",
        metavar="DG[,DG...]",
        help="DGs whose nodes run elsewhere (another machine, started there with "
        "--only-dg): not started here, but waited for; use --discovery subnet",
    )
    g.add_argument(
        "--only-dg",
        default=None,
        metavar="DG",
        help="start only the nodes of this DG (droop, gp_estimator, lrmpc) for a run "
        "whose orchestrator runs elsewhere with --external-dgs DG; they stop when "
        "the run ends",
    )
    add_process_arguments(g)


def add_process_arguments(g) -> None:
    """How the nodes run: --compose, --clock-every."""
    g.add_argument(
        "--compose",
        nargs="?",
        const="all",
        default=None,
        choices=("dg", "all"),
        help="run nodes together in one process each, still separate nodes on their "
        "topics with one EventsExecutor per process: 'dg' the nodes of each DG (the plant "
        "on its own), 'all' (the default of a bare --compose) every node in one process. "
        "Without it every node has its own process (isolation: a crash takes one node)",
    )
    g.add_argument(
        "--clock-every",
        type=int,
        default=4,
        help="publish /clock every N steps (default 4: 1 kHz of simulated time)",
    )


def options_from_args(args) -> RosOptions:
    """RosOptions of the command line; ValueError naming a bad option."""
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise ValueError(f"--domain-id must be in 0..232, got {args.domain_id}")
    for name in ("real_time_factor", "command_timeout", "estimate_timeout", "startup_timeout"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if args.clock_every < 1:
        raise ValueError(f"--clock-every must be >= 1, got {args.clock_every}")
    try:
        run_id = check_run_id(args.run_id or ("" if args.only_dg else new_run_id()))
    except ValueError as exc:
        raise ValueError(f"--run-id {exc}") from None
    interface = args.interface
    if args.discovery == "subnet" and interface is None:
        interface = default_interface_address()
    elif interface is not None and args.discovery != "subnet":
        raise ValueError("--interface goes with --discovery subnet")
    return RosOptions(
        run_id=run_id,
        interface=interface,
        domain_id=args.domain_id if args.domain_id is not None else default_domain_id(),
        discovery=args.discovery,
        plant_mode=args.plant_mode,
        real_time_factor=args.real_time_factor,
        plant_timeout_s=args.command_timeout,
        estimate_timeout_s=args.estimate_timeout,
        startup_timeout_s=args.startup_timeout,
        clock_every_steps=args.clock_every,
        progress=not args.quiet,
        external_dgs=tuple(d.strip() for d in args.external_dgs.split(",") if d.strip()),
        compose=args.compose or "",
    )


def main_ros(args, scenario, settings, out: Path) -> int:
    """The ``ros`` branch of lrmpc-launch; returns the exit code."""
    try:
        opt = options_from_args(args)
    except ValueError as exc:
        print(f"lrmpc-launch: {exc}", file=sys.stderr)
        return 2
    try:
        from lrmpc_ros.apps.orchestrator import ros_mode
    except ImportError as exc:
        print(
            f"lrmpc-launch: --mode ros needs ROS 2 (rclpy): {exc}; use --mode inprocess without it",
            file=sys.stderr,
        )
        return 2
    opt.log_dir = Path(out) / "logs"
    network = opt.discovery + (f" on {opt.interface}" if opt.interface else "")
    if args.only_dg:
        print(
            f"lrmpc-launch: nodes of {args.only_dg} only, domain {opt.domain_id}, discovery "
            f"{network}; node logs in {opt.log_dir}/",
            file=sys.stderr,
        )
        return ros_mode.run_dg(
            scenario, args.scenario, args.controller, args.seed, settings, args.only_dg, opt
        )
    t0 = time.perf_counter()
    print(
        f"lrmpc-launch: ROS mode, domain {opt.domain_id}, run {opt.run_id}, discovery "
        f"{network}, plant {opt.plant_mode}"
        + (f", composed ({opt.compose})" if opt.compose else "")
        + f"; node logs in {opt.log_dir}/",
        file=sys.stderr,
    )
    tap = None
    if args.record is not None:
        bag = Path(args.record) if args.record else Path(out) / "bag"
        tap = _bag_tap(bag, scenario, args, opt.run_id)
        if tap is None:
            return 2
        opt.taps = [tap]
    res = None
    try:
        res = ros_mode.run_ros(scenario, args.scenario, args.controller, args.seed, settings, opt)
    finally:
        if tap is not None:  # close the bag whatever happened: nothing recorded is lost
            tap.set_run_meta(timing=res.timing if res is not None else {})
            tap.close()
            print(f"  recording in {bag}", file=sys.stderr)
    if res.status == "ok" and res.record is not None:
        summary = summarize(res.record, status="ok", **res.timing)
        summary["ros"] = res.ros
        if getattr(args, "commissioning", None):
            summary["commissioning"] = args.commissioning
        add_command_latency(summary, res.ros.get("plant", {}))
        write_outputs(res.record, summary, out, with_figures=not args.no_figures)
        print_summary(summary)
        print_command_latency(summary)
        print(
            f"  results in {out}/ (summary.json, report.md, figures); "
            f"total {time.perf_counter() - t0:.1f} s"
        )
        return exit_code(summary["status"])
    _write_failure(res, scenario, args, out)
    # a signal: 128 + its number (SIGINT 130, SIGTERM 143), as a shell reports it
    return exit_code(res.status) if res.signum is None else 128 + res.signum


def _bag_tap(bag: Path, scenario, args, run_id: str):
    """The rosbag2 writer of ``--record``, of every topic of the run (None, with a
    message, if ``bag`` exists)."""
    if bag.exists():
        print(f"lrmpc-launch: --record: {bag} exists; choose another path", file=sys.stderr)
        return None
    bag.parent.mkdir(parents=True, exist_ok=True)
    topics = run_topics(scenario, args.controller)
    return BagTap.for_run(bag, scenario, args.controller, args.seed, topics, run_id)


def _write_failure(res, scenario, args, out: Path) -> None:
    """The message, and summary.json (with whatever else can be written) of a failed run."""
    print(f"lrmpc-launch: run {res.status}: {res.message}", file=sys.stderr)
    summary = failed_summary(res, scenario, args.controller, args.seed)
    summary["ros"] = res.ros
    out.mkdir(parents=True, exist_ok=True)
    try:
        write_outputs(res.record, summary, out, with_figures=False)
    except Exception:  # noqa: BLE001 - at least summary.json must be there
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"  summary (status {res.status}) in {out}/summary.json", file=sys.stderr)


def failed_summary(result, scenario, controller: str, seed: int) -> dict[str, Any]:
    """summary.json of a run that did not complete: the steps it recorded, summarised
    (THD only where its whole window was reached, else null with the reason), or the
    header alone when nothing was recorded."""
    rec = result.record
    failure = {"message": result.message, "node": result.failed_node}
    if rec is not None and rec.dgs and all(len(d.get("t", ())) for d in rec.dgs.values()):
        steps = max(len(d["t"]) for d in rec.dgs.values())
        t_end, window = steps * scenario.T_s, tuple(rec.meta["thd_window_s"])
        reached = t_end >= window[1] - 1e-9
        if not reached:  # without the waveforms summarize gives no THD (null)
            rec = replace(rec, fine={k: v for k, v in rec.fine.items() if not k.endswith("_abc")})
        try:
            s = summarize(rec, status=result.status, **result.timing)
        except Exception as exc:  # noqa: BLE001 - partial data: fall back to the header only
            failure["summary_error"] = repr(exc)
            s = None
        if s is not None:
            s["failure"] = failure
            if not reached:
                reason = (
                    f"the run ended at {t_end:.6g} s, before the end of the THD window "
                    f"[{window[0]:g}, {window[1]:g}] s"
                )
                for d in s["dgs"].values():
                    d["thd_reason"] = reason
            return s
    meta = run_meta(scenario, controller, "ros", seed)
    return {
        "scenario": meta["scenario"],
        "controller": controller,
        "mode": "ros",
        "status": result.status,
        "seed": int(seed),
        "steps": 0,
        "sim_time_s": 0.0,
        "failure": failure,
        "dgs": {},
    }
