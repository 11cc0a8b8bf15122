"""A run's outputs on disk (run.npz, summary.json, report.md, figures) and on the console."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.apps.results.writer import figures, write_report


def print_summary(s: dict[str, Any]) -> None:
    """The summary in a few lines: per DG THD, tracking errors, fallbacks, disturbance
    coverage, step time, and why a run is not "ok"."""
    print(
        f"{s['scenario']} / {s['controller']} / {s['mode']}: status {s['status']}, "
        f"{s['steps']} steps, {s['sim_time_s']:.3f} s simulated"
        + (f", {s['wall_per_step_ms']:.3f} ms wall per step" if "wall_per_step_ms" in s else "")
    )
    for dg, d in s["dgs"].items():
        thd = d["thd_percent"]
        print(f"  {dg}: THD {thd:.3f} %" if thd is not None else f"  {dg}: THD n/a", end="")
        print(
            f" over {d['thd_window_s']} s, v_d rms err {d['v_d_rms_error']:.3f} V, "
            f"v_q rms err {d['v_q_rms_error']:.3f} V, fallbacks {d['fallbacks']}, "
            f"violations {d['constraint_violations']}{_coverage_text(d)}"
        )
        print(f"       {_timing_line(d)}")
    for dg, reasons in s.get("status_reasons", {}).items():
        for reason in reasons:
            print(f"  {s['status']}: {dg}: {reason}")


def _coverage_text(d: dict[str, Any]) -> str:
    cov = d.get("w_coverage")
    return f", w inside W on {100 * cov:.1f} % of steps" if cov is not None else ""


def _us(stats: dict[str, Any] | None) -> str:
    if not stats or stats.get("median") is None or stats["median"] != stats["median"]:
        return "n/a"
    return f"{stats['median']:.1f}/{stats['p99']:.1f}"


def _timing_line(d: dict[str, Any]) -> str:
    """Controller compute per step: to the command and its QP, median/p99 [us], misses;
    the bookkeeping after the command and the steps whose two parts exceeded T_s."""
    qp = _us(d.get("qp_time_us"))
    qp_text = f", QP {qp} us" if qp != "n/a" else ", no QP"
    post = _us(d.get("post_step_us"))
    post_text = (
        f", then {post} us after it (over T_s in all: {d.get('period_overruns', 'n/a')})"
        if post != "n/a"
        else ""
    )
    return (
        f"step {_us(d.get('step_time_us'))} us{qp_text} (median/p99), "
        f"deadline misses {d.get('deadline_misses', 'n/a')}{post_text}"
    )


def write_outputs(rec: RunRecord, summary: dict[str, Any], out: Path, with_figures: bool) -> None:
    """run.npz, summary.json, report.md and (``with_figures``) the PNG figures in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    rec.save(out / "run.npz")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n")
    figs = figures(rec, out) if with_figures else []
    write_report(rec, summary, out, figs)
