"""Benchmark: N = 1, 2, 4, 8 DGs in-process, ROS (a process per node) and ROS composed.

    .venv/bin/python benchmarks/bench_scaling.py --steps 800 --json scaling.json \
        --figure docs/scaling.png

The N-DG case is eight-dg-droop with its first N DGs and each load scaled by N / 8 (every
DG carries about the same), cut to ``--steps`` steps. Per case: wall time per simulated
250 us step, the real-time factor, CPU time per step of every process (from /proc,
GP worker processes not counted; in-process: not measured, its set-up cannot be told
apart from its loop) and the command latency
(measurement k published -> command k at the plant, ROS modes: the median over the DGs
of their median, and the largest p99). Composed is ``--compose dg`` (the plant alone,
one process per DG) by default, ``--composed all`` puts every node into one process.
Results of the same N agree bit for bit across the modes (tested elsewhere); here only
the time is measured.

Network rule: own domain (default 98), every socket on loopback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

NS = (1, 2, 4, 8)
MODES = ("inprocess", "ros", "composed")


def scenario_of(n: int, steps: int, tmp: Path) -> str:
    """eight-dg-droop with its first ``n`` DGs, loads scaled by n / 8, ``steps`` long."""
    from lrmpc_ros.common.config_paths import scenario_path

    data = yaml.safe_load(Path(scenario_path("eight-dg-droop")).read_text())
    keep = [f"dg{i}" for i in range(1, n + 1)]
    data["name"] = f"scaling-{n}dg"
    data["dgs"] = {dg: data["dgs"][dg] for dg in keep}
    data["network"]["lines"] = [ln for ln in data["network"]["lines"] if ln["from"] in keep]
    data["network"]["buses"]["pcc"]["shunt_Q"] *= n / 8
    scale = n / 8
    for ld in data["loads"]:
        for key in ("S", "S1", "P", "Q"):
            if key in ld:
                ld[key] = float(ld[key]) * scale
    data["duration"] = steps * 250e-6
    data["loads"] = [ld for ld in data["loads"] if ld["t_on"] < data["duration"]]
    data["metrics"]["thd_window"] = [0.0, 0.05]  # three cycles: a figure, not a result
    path = tmp / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def run_case(n: int, mode: str, a, tmp: Path) -> dict:
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.orchestrator.planning import RosOptions
    from lrmpc_ros.apps.orchestrator.ros_mode import run_ros
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from plant_sim_node.scenario import load_scenario

    path = scenario_of(n, a.steps, tmp)
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, a.controller)
    out: dict = {"n_dgs": n, "mode": mode, "steps": sc.n_steps}
    if mode == "inprocess":
        _, timing = run_inprocess(sc, a.controller, 0, settings, progress=False)
        wall = timing["wall_time_s"]  # the loop alone, as the plant times the ROS run
        out["cpu_us_per_step"] = {}  # the set-up's CPU cannot be told from the loop's here
    else:
        compose = a.composed if mode == "composed" else ""
        opt = RosOptions(domain_id=a.domain_id, progress=False, compose=compose)
        res = run_ros(sc, path, a.controller, 0, settings, opt)
        if res.status != "ok":
            raise RuntimeError(f"{n} DGs, {mode}: run {res.status}: {res.message}")
        done = res.ros["plant"]
        wall = float(done["wall_time_s"])
        out["cpu_us_per_step"] = {
            k: (round(1e6 * v / sc.n_steps, 1) if v is not None else None)
            for k, v in res.cpu_s.items()
        }
        med = [float(done[f"latency.{dg}.median_us"]) for dg in sc.dg_names]
        p99 = [float(done[f"latency.{dg}.p99_us"]) for dg in sc.dg_names]
        out["command_latency_us"] = {"median": float(np.median(med)), "p99_max": max(p99)}
    out["wall_per_step_us"] = 1e6 * wall / sc.n_steps
    out["real_time_factor"] = sc.n_steps * sc.T_s / wall
    cpu = [v for v in out["cpu_us_per_step"].values() if v is not None]
    out["cpu_us_per_step_total"] = round(sum(cpu), 1) if cpu else None
    return out


def table(rows: list[dict]) -> str:
    """The markdown table of docs/realtime.md."""
    lines = [
        "| N DGs | mode | wall per step [ms] | RTF | CPU per step, all processes [ms] "
        "| command latency median / p99 max [ms] |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lat = r.get("command_latency_us")
        lat_text = f"{lat['median'] / 1e3:.2f} / {lat['p99_max'] / 1e3:.2f}" if lat else "-"
        cpu = r["cpu_us_per_step_total"]
        cpu_text = f"{cpu / 1e3:.2f}" if cpu is not None else "-"
        lines.append(
            f"| {r['n_dgs']} | {r['mode']} | {r['wall_per_step_us'] / 1e3:.2f} | "
            f"{r['real_time_factor']:.3f} | {cpu_text} | {lat_text} |"
        )
    return "\n".join(lines)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for mode, marker, color in zip(MODES, "osd", ("C0", "C1", "C2"), strict=True):
        rs = [r for r in rows if r["mode"] == mode]
        if not rs:
            continue
        ns = [r["n_dgs"] for r in rs]
        wall = [r["wall_per_step_us"] / 1e3 for r in rs]
        ax1.plot(ns, wall, marker=marker, color=color, label=mode)
        if mode != "inprocess":
            lat = [r["command_latency_us"]["median"] / 1e3 for r in rs]
            ax2.plot(ns, lat, marker=marker, color=color, label=mode)
    ax1.axhline(0.25, color="k", lw=0.8, ls="--", label="real time (T_s = 0.25 ms)")
    for ax, title in ((ax1, "wall time per step [ms]"), (ax2, "command latency, median [ms]")):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xticks(NS, [str(n) for n in NS])
        ax.set_xlabel("DGs")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--controller", default="lrmpc")
    ap.add_argument("--ns", default=",".join(map(str, NS)), help="DG counts, comma-separated")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--composed", default="dg", choices=("dg", "all"))
    ap.add_argument("--domain-id", type=int, default=98)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.steps < 200:
        ap.error("--steps must be >= 200 (the THD window of the summary: 50 ms)")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in a.ns.split(",")):
            for mode in a.modes.split(","):
                rows.append(run_case(n, mode, a, Path(tmp)))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    print(table(rows))
    if a.json:
        a.json.write_text(json.dumps(rows, indent=2) + "\n")
    if a.figure:
        figure(rows, a.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
