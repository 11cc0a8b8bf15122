"""``lrmpc-launch``: run a scenario with a controller, write summary.json, report.md, figures.

    lrmpc-launch --scenario single-dg-harmonic --controller lrmpc              # ROS 2 nodes
    lrmpc-launch --scenario single-dg-harmonic --controller lrmpc --mode inprocess

Outputs go straight into --out (default results/<scenario>/<controller>/).

Everything that can be checked is checked before anything runs, with exit code 2 in both
modes: the scenario, the params files (every setting the run uses, named by node and
key), the ROS options, and that --out can be written. A load beyond the rating of the DGs
that supply it is a warning naming it. SIGTERM ends a run like Ctrl-C (status
"interrupted", exit code 143 instead of 130) and still leaves summary.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import tempfile
import time
from pathlib import Path

from lrmpc_ros.apps.orchestrator.commissioning import (
    apply_commissioning,
    check_commission,
    commission,
    describe,
)
from lrmpc_ros.apps.orchestrator.context import Terminated
from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.ros_cli import add_ros_arguments, main_ros
from lrmpc_ros.apps.orchestrator.settings import (
    check_settings,
    design_box_warnings,
    dg_settings,
    droop_configs,
    load_warnings,
)
from lrmpc_ros.apps.results.outputs import print_summary, write_outputs
from lrmpc_ros.apps.results.summary import exit_code, summarize
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.control.factory import CONTROLLERS
from plant_sim_node.scenario import load_scenario

MODES = ("ros", "inprocess")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lrmpc-launch",
        description="Run a microgrid scenario with one controller per DG and report the results.",
    )
    p.add_argument(
        "--scenario",
        default="single-dg-harmonic",
        help="scenario name in config/scenarios or a path to a YAML file",
    )
    p.add_argument("--controller", default="lrmpc", choices=CONTROLLERS)
    p.add_argument(
        "--mode",
        default=MODES[0],
        choices=MODES,
        help="ros (default): plant, GP estimators and controllers as ROS 2 nodes, "
        "one process each, over DDS; inprocess: the same cores in one process, no DDS",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output directory (default results/<scenario>/<controller>/)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    p.add_argument(
        "--params-file",
        type=Path,
        action="append",
        default=None,
        help="ROS 2 params file(s) for the controller side "
        "(default config/lrmpc.yaml and config/gp_estimator.yaml)",
    )
    p.add_argument(
        "--commission",
        action="store_true",
        help="mpc / rmpc / lrmpc: first a commissioning run (in-process, seed + 1, lrmpc "
        "with its filter estimate on), then this run with each DG's model at that "
        "estimate (mpc.model_d*_rel; docs/preview.md section 7)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_ros_arguments(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with _signals_as_interrupt():
        try:
            scenario = load_scenario(args.scenario)
            files = args.params_file or [
                config_dir() / "lrmpc.yaml",
                config_dir() / "gp_estimator.yaml",
            ]
            settings = {dg: dg_settings(files, dg, args.controller) for dg in scenario.dg_names}
            check_settings(settings, args.controller)
            if args.commission:
                check_commission(args.controller, settings)
            droop_configs(scenario)  # a bad droop setting fails here, before any run
            out = args.out or Path("results") / scenario.name / args.controller
            check_writable(out)
        except (ValueError, FileNotFoundError) as exc:
            print(f"lrmpc-launch: {exc}", file=sys.stderr)
            return 2
        args.commissioning = None
        if args.commission:
            try:
                args.commissioning = _commission(args, scenario, files, settings)
            except ValueError as exc:
                print(f"lrmpc-launch: {exc}", file=sys.stderr)
                return 2
        for warning in load_warnings(scenario) + design_box_warnings(scenario, settings):
            print(f"lrmpc-launch: warning: {warning}", file=sys.stderr)
        if args.mode == "ros":
            return main_ros(args, scenario, settings, out)
        return main_inprocess(args, scenario, settings, out)


def main_inprocess(args, scenario, settings, out: Path) -> int:
    """The ``inprocess`` branch: run, write the outputs; an interrupt leaves a summary."""
    t0 = time.perf_counter()
    try:
        rec, timing = run_inprocess(
            scenario, args.controller, args.seed, settings, progress=not args.quiet
        )
    except ValueError as exc:  # a parameter rejected by a core at construction
        print(f"lrmpc-launch: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else 2
        name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
        summary = {
            "scenario": scenario.name,
            "controller": args.controller,
            "mode": "inprocess",
            "status": "interrupted",
            "seed": int(args.seed),
            "steps": 0,
            "sim_time_s": 0.0,
            "failure": {
                "message": f"interrupted ({name}); the in-process run keeps no partial record"
            },
            "dgs": {},
        }
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(
            f"lrmpc-launch: run interrupted ({name}); summary in {out}/summary.json",
            file=sys.stderr,
        )
        return 128 + signum
    summary = summarize(rec, status="ok", **timing)
    if args.commissioning:
        summary["commissioning"] = args.commissioning
    write_outputs(rec, summary, out, with_figures=not args.no_figures)
    print_summary(summary)
    print(
        f"  results in {out}/ (summary.json, report.md, figures); "
        f"total {time.perf_counter() - t0:.1f} s"
    )
    return exit_code(summary["status"])


def _commission(args, scenario, files, settings) -> dict:
    """--commission: the commissioning run, its estimates applied to ``settings``."""
    t0 = time.perf_counter()
    print(
        f"lrmpc-launch: commissioning run (in-process, lrmpc, seed {args.seed + 1}) ...",
        file=sys.stderr,
    )
    estimates = commission(scenario, files, args.seed + 1)
    apply_commissioning(settings, estimates)
    print(describe(estimates) + f"\n  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return estimates


def check_writable(out: Path) -> None:
    """``out`` exists (created if need be) and a file can be written in it; ValueError
    naming it otherwise, before anything runs."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".lrmpc-write-check-"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


@contextlib.contextmanager
def _signals_as_interrupt():
    """While a run is on, SIGTERM and SIGINT raise :class:`Terminated` (a
    KeyboardInterrupt) in the main thread and stay requested until the run handles them
    (a Ctrl-C raised inside a ROS callback was lost); the previous handlers afterwards."""

    def handler(signum, _frame):
        Terminated.raise_now(signum)

    Terminated.requested = None
    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        Terminated.requested = None


if __name__ == "__main__":
    sys.exit(main())
