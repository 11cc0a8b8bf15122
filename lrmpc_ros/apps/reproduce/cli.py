"""``lrmpc-reproduce``: run every job of the paper's results and write the report.

    lrmpc-reproduce [--out DIR] [--jobs N] [--quick]

Writes DIR/report.md (every table with our value beside the paper's and the difference,
the droop case, the robustness sweep, the rating sweep, the paper preset and what each
departure does, the figures) and DIR/results.json (the same numbers and every run's
summary.json). docs/reproduce.md describes each section.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.reproduce import departures, droop, paper_tables, rating, robustness
from lrmpc_ros.apps.reproduce.commissioned import results as commissioned_results
from lrmpc_ros.apps.reproduce.figures import all_figures
from lrmpc_ros.apps.reproduce.plan import plan, second_phase
from lrmpc_ros.apps.reproduce.previewed import results as previewed_results
from lrmpc_ros.apps.reproduce.report import write_report, write_results
from lrmpc_ros.apps.reproduce.runs import Runs
from lrmpc_ros.apps.reproduce.workers import run_jobs


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lrmpc-reproduce",
        description="Reproduce the paper's Tables II-IV, the droop case, the robustness and "
        "rating sweeps and the paper's literal formulation; write report.md and results.json.",
    )
    p.add_argument("--out", type=Path, default=Path("results/reproduce"), help="output directory")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--quick", action="store_true", help="a short list of runs (for the tests)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def sections_of(runs: Runs, quick: bool) -> dict[str, Any]:
    """Every section's results from the finished runs."""
    return {
        "paper_tables": paper_tables.results(runs),
        "droop": droop.results(runs, quick),
        "robustness": robustness.results(runs, quick),
        "rating": rating.results(runs, quick),
        "departures": departures.results(runs),
        "commissioned": commissioned_results(runs, quick),
        "previewed": previewed_results(runs, quick),
    }


def _cpu_time_s() -> float:
    """CPU time of this process and its finished children (the workers) [s]."""
    own, children = (
        resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
    )
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.jobs < 1:
        print("lrmpc-reproduce: --jobs must be >= 1", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    load_at_start = os.getloadavg()[0]
    jobs = plan(args.quick)
    results = run_jobs(jobs, args.jobs, progress=not args.no_progress)
    second = second_phase(Runs(results), args.quick)  # models at the first runs' estimates
    if second:
        results.update(run_jobs(second, args.jobs, progress=not args.no_progress))
    jobs += second
    runs = Runs(results)
    sections = sections_of(runs, args.quick)
    args.out.mkdir(parents=True, exist_ok=True)
    figures = all_figures(runs, sections, args.out)
    failed = {job.label: r["error"] for job, r in runs.items() if r["error"]}
    meta = {
        "quick": args.quick,
        "jobs": args.jobs,
        "runs": len(jobs),
        "failed_runs": len(failed),
        "wall_time_s": time.perf_counter() - t0,
        "cpu_time_s": _cpu_time_s(),
        # the wall time depends on what else the machine runs: the one-minute load
        # average when the reproduction started says how much that was
        "load_average_at_start": load_at_start,
    }
    write_results(args.out, sections, runs, meta)
    report = write_report(args.out, sections, figures, meta)
    for label, error in failed.items():
        print(f"lrmpc-reproduce: run failed: {label}: {error}", file=sys.stderr)
    print(f"{report} ({len(jobs)} runs, {meta['wall_time_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
