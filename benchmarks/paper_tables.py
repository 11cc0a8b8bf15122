"""Reproduce the paper's Tables II-IV in one process: voltage THD per scenario and controller.

    .venv/bin/python benchmarks/paper_tables.py [--out results/paper_tables.json]

Every number comes from a full closed-loop run of lrmpc-launch's in-process mode with the
shipped config (no per-scenario tuning). Prints Markdown tables next to the paper's values.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.results.summary import summarize
from plant_sim_node.scenario import load_scenario

CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")
PAPER = {  # scenario -> (LRMPC, RMPC, MPC, PI) voltage THD % from the paper (None: not given)
    "table2-5-7-11-thd30.83": (1.97, 2.02, 3.58, None),
    "table2-5-7-11-thd41.69": (2.03, 2.07, 3.67, None),
    "table2-5-7-11-thd51.39": (2.07, 2.15, 3.91, None),
    "table2-5-11-13-thd31.49": (2.02, 2.11, 3.62, None),
    "table2-5-11-13-thd44.62": (2.12, 2.24, 3.76, None),
    "table2-5-11-13-thd52.71": (2.21, 2.36, 4.02, None),
    "table3-5-7-11-thd38": (2.01, 2.08, 3.62, 3.74),
    "single-dg-harmonic": (2.01, None, None, None),
    "single-dg-cpl": (2.39, 2.48, None, 3.95),
}


def fmt(v):
    return "-" if v is None else f"{v:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("results/paper_tables.json"))
    args = ap.parse_args()
    rows = {}
    t0 = time.perf_counter()
    for scen in PAPER:
        sc = load_scenario(scen)
        rows[scen] = {}
        for ctrl in CONTROLLERS:
            rec, timing = run_inprocess(sc, ctrl, 0, None, progress=False)
            s = summarize(rec, **timing)["dgs"]["dg1"]
            rows[scen][ctrl] = {
                "thd_percent": s["thd_percent"],
                "fallbacks": s["fallbacks"],
                "v_d_mean_error": s["v_d_mean_error"],
                "tube_v_d_mean": s["tube"].get("v_d", {}).get("mean"),
            }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rows, indent=2))
    print("| scenario | " + " | ".join(f"{c} (paper)" for c in CONTROLLERS) + " | fallbacks |")
    print("|---|" + "---|" * (len(CONTROLLERS) + 1))
    for scen, r in rows.items():
        cells = [
            f"{fmt(r[c]['thd_percent'])} ({fmt(p)})"
            for c, p in zip(CONTROLLERS, PAPER[scen], strict=True)
        ]
        fb = "/".join(str(r[c]["fallbacks"]) for c in CONTROLLERS)
        print(f"| {scen} | " + " | ".join(cells) + f" | {fb} |")
    print()
    print("| scenario | mean v_d tube margin lrmpc / rmpc [V] | ratio |")
    print("|---|---|---|")
    for scen, r in rows.items():
        a, b = r["lrmpc"]["tube_v_d_mean"], r["rmpc"]["tube_v_d_mean"]
        print(f"| {scen} | {a:.1f} / {b:.1f} | {a / b:.2f} |")
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
