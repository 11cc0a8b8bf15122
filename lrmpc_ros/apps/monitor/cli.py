"""``lrmpc-monitor``: look at a running ROS 2 system without the ros2 command line.

    lrmpc-monitor list                       # topics: type, publishers, subscribers
    lrmpc-monitor nodes [-v]                 # nodes and their endpoints
    lrmpc-monitor echo /dg1/measurement [--once] [--csv] [--field v_d,v_q]
    lrmpc-monitor hz /dg1/measurement        # sim-time and wall-time rate
    lrmpc-monitor dashboard                  # live view of every DG
    lrmpc-monitor record --out run.bag [TOPICS...]

Every subcommand takes ``--domain-id`` (default $ROS_DOMAIN_ID, else 42 as lrmpc-launch)
and ``--discovery localhost|subnet`` (default $ROS_AUTOMATIC_DISCOVERY_RANGE, else
localhost). Only rclpy and standard messages are used: what it shows is what ``ros2
topic`` shows, and it works beside a full ROS 2 install.
"""

from __future__ import annotations

import argparse
import json
import sys

from lrmpc_ros.apps.monitor import dashboard, echo, hz, record
from lrmpc_ros.apps.monitor import graph as G


def _cmd_list(args) -> int:
    with G.session(args.domain_id, args.discovery) as s:
        G.wait_for_graph(s, timeout_s=max(5.0, args.wait), min_s=args.wait)
        rows = G.topics(s.node, include_hidden=args.all)
    if args.json:
        print(json.dumps([r.__dict__ for r in rows], indent=2))
    else:
        print(G.format_topics(rows, verbose=args.verbose))
    return 0


def _cmd_nodes(args) -> int:
    with G.session(args.domain_id, args.discovery) as s:
        G.wait_for_graph(s, timeout_s=max(5.0, args.wait), min_s=args.wait)
        rows = G.nodes(s.node, include_hidden=args.all)
    if args.json:
        print(json.dumps([r.__dict__ for r in rows], indent=2))
    else:
        print(G.format_nodes(rows, verbose=args.verbose))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lrmpc-monitor",
        description=__doc__.split("\n")[0].replace("``", ""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.split("\n")[2:9]),
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def cmd(name: str, help_text: str):
        sp = sub.add_parser(name, help=help_text, description=help_text)
        G.add_connection_arguments(sp)
        return sp

    for name, text in (
        ("list", "every topic with its type, publisher and subscriber counts"),
        ("nodes", "every node with its publisher, subscriber, service counts"),
    ):
        sp = cmd(name, text)
        sp.add_argument(
            "-v",
            "--verbose",
            action="store_true",
            help="also the nodes of each topic / the topics of each node",
        )
        sp.add_argument(
            "-a",
            "--all",
            action="store_true",
            help="include hidden topics and nodes (names starting with _)",
        )
        sp.add_argument("--json", action="store_true", help="machine-readable output")
        sp.add_argument(
            "--wait",
            type=float,
            default=2.0,
            help="seconds of discovery at least (up to 5 s while nothing is "
            "found; there is no ros2 daemon that would remember the graph)",
        )
        sp.set_defaults(func=_cmd_list if name == "list" else _cmd_nodes)
    sp = cmd("echo", "print the messages of a topic (YAML-like, or CSV)")
    echo.add_arguments(sp)
    sp.set_defaults(func=echo.run)
    sp = cmd("hz", "message rate of a topic, in simulated time (stamps) and wall time")
    hz.add_arguments(sp)
    sp.set_defaults(func=hz.run)
    sp = cmd("dashboard", "live terminal view: voltages, THD, GP, controller, tube, nodes")
    dashboard.add_arguments(sp)
    sp.set_defaults(func=dashboard.run)
    sp = cmd("record", "record topics to a rosbag2 (MCAP) until Ctrl-C")
    record.add_arguments(sp)
    sp.set_defaults(func=record.run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        print(
            f"lrmpc-monitor: --domain-id must be in 0..232, got {args.domain_id}", file=sys.stderr
        )
        return 2
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        print(
            f"lrmpc-monitor: rclpy is not importable ({exc}); run `make venv` or source a "
            "ROS 2 Jazzy install",
            file=sys.stderr,
        )
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
