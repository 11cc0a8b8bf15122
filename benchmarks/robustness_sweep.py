"""Robustness sweep: every controller on a grid of true plants (dR, dL, dC), in-process.

For each grid point and controller: voltage THD, constraint violations, run status,
w_coverage (summary.json) and the spectral radius of the controller's linear closed
loop with that plant, without load and (tube controllers) with the design loads
(lrmpc_ros.control.robustness). Writes a markdown table and a heat map (status over
dL x dC, one panel per controller, dR fixed) to --out.

    .venv/bin/python benchmarks/robustness_sweep.py --scenario single-dg-harmonic \
        --dL -0.3 -0.2 -0.1 0 0.1 0.2 0.3 --dC -0.2 -0.1 0 0.1 0.2 --dR 0.1 --jobs 2

``--stage-weights`` prints instead the search that chose the stage weights q_i, r_u
(lrmpc_ros.control.robust_design.stage_weight_search) as a markdown table.
"""

from __future__ import annotations

import argparse
import copy
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import yaml

CONTROLLERS = ("pi", "mpc", "rmpc", "lrmpc")
STATUS_LEVEL = {"ok": 0, "degraded": 1, "unstable": 2}


def _run(args):
    """One in-process run: (controller, (dR, dL, dC), summary fields, spectral radius)."""
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from lrmpc_ros.apps.results.summary import summarize
    from lrmpc_ros.common.config_paths import config_dir
    from lrmpc_ros.common.dg import Uncertainty
    from lrmpc_ros.control.factory import make_controller
    from lrmpc_ros.control.robustness import loaded_spectral_radius_at, spectral_radius_at
    from plant_sim_node.scenario import parse_scenario

    scenario_name, controller, unc = args
    path = config_dir() / "scenarios" / f"{scenario_name}.yaml"
    d = copy.deepcopy(yaml.safe_load(path.read_text()))
    for dg in d["dgs"].values():
        dg["uncertainty"] = dict(zip(("dR_rel", "dL_rel", "dC_rel"), unc, strict=True))
    sc = parse_scenario(d, source=str(path))
    settings = default_settings(sc.dg_names, controller)
    rec, timing = run_inprocess(sc, controller, 0, settings, progress=False)
    s = summarize(rec, **timing)
    dg = sorted(s["dgs"])[0]
    nominal = sc.dgs[dg].nominal
    ctrl = make_controller(controller, nominal, {})
    rho = spectral_radius_at(ctrl, nominal, Uncertainty(*unc))
    rho_load = None
    if controller != "pi":
        load = ctrl.config.w2_load_current_pu
        rho_load = loaded_spectral_radius_at(ctrl, nominal, Uncertainty(*unc), load)
    sd = s["dgs"][dg]
    return (
        controller,
        tuple(unc),
        {
            "status": s["status"],
            "thd_percent": sd["thd_percent"],
            "violations": sd["constraint_violations"],
            "w_coverage": sd["w_coverage"],
            "rho": rho,
            "rho_load": rho_load,
        },
    )


def _table(results, grid) -> str:
    lines = [
        "| dR | dL | dC | " + " | ".join(CONTROLLERS) + " |",
        "|---|---|---|" + "---|" * len(CONTROLLERS),
    ]
    for unc in grid:
        cells = []
        for c in CONTROLLERS:
            r = results[(c, unc)]
            thd = "n/a" if r["thd_percent"] is None else f"{r['thd_percent']:.2f} %"
            cov = "" if r["w_coverage"] is None else f", W {100 * r['w_coverage']:.0f} %"
            rho = f"rho {r['rho']:.3f}"
            if r.get("rho_load") is not None:
                rho += f" / {r['rho_load']:.3f}"
            cells.append(f"{r['status']} {thd}, {r['violations']} viol, {rho}{cov}")
        lines.append(
            f"| {unc[0]:+.2f} | {unc[1]:+.2f} | {unc[2]:+.2f} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def _heatmap(results, dRs, dLs, dCs, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dR = dRs[0]
    fig, axes = plt.subplots(1, len(CONTROLLERS), figsize=(3.2 * len(CONTROLLERS), 3.2))
    for ax, c in zip(axes, CONTROLLERS, strict=True):
        img = np.array(
            [
                [STATUS_LEVEL.get(results[(c, (dR, dL, dC))]["status"], 2) for dL in dLs]
                for dC in dCs
            ]
        )
        ax.imshow(img, origin="lower", cmap="RdYlGn_r", vmin=0, vmax=2, aspect="auto")
        ax.set_xticks(range(len(dLs)), [f"{v:+.2f}" for v in dLs], rotation=90)
        ax.set_yticks(range(len(dCs)), [f"{v:+.2f}" for v in dCs])
        ax.set_title(c)
        ax.set_xlabel("dL / L_f")
        for i, dC in enumerate(dCs):
            for j, dL in enumerate(dLs):
                thd = results[(c, (dR, dL, dC))]["thd_percent"]
                ax.text(
                    j, i, "-" if thd is None else f"{thd:.1f}", ha="center", va="center", fontsize=6
                )
    axes[0].set_ylabel("dC / C_f")
    fig.suptitle(f"status (green ok, yellow degraded, red unstable) and THD %, dR = {dR:+.2f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _stage_weight_table(q_i_grid, r_u_grid) -> str:
    from lrmpc_ros.common.dg import DGParameters
    from lrmpc_ros.control.factory import make_controller
    from lrmpc_ros.control.robust_design import stage_weight_search

    params = DGParameters()
    rmpc = make_controller("rmpc", params, {})
    cfg = rmpc.config
    rows = stage_weight_search(
        params,
        (cfg.dR_rel, cfg.dL_rel, cfg.dC_rel),
        cfg.w2_load_current_pu,
        rmpc.mpc.design.K,
        q_i_grid,
        r_u_grid,
        cfg.horizon,
        cfg.q_v,
        cfg.q_u_prev,
    )
    lines = [
        "| q_i | r_u | mpc law: nominal rho | mpc law: worst rho (box, loads) "
        "| tube plan law: worst rho |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['q_i']:g} | {r['r_u']:g} | {r['mpc_nominal']:.3f} | {r['mpc']:.3f} "
            f"| {r['tube']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="single-dg-harmonic")
    p.add_argument("--dR", type=float, nargs="+", default=[0.1])
    p.add_argument("--dL", type=float, nargs="+", default=[-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3])
    p.add_argument("--dC", type=float, nargs="+", default=[-0.2, -0.1, 0.0, 0.1, 0.2])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("results/robustness_sweep"))
    p.add_argument("--stage-weights", action="store_true")
    p.add_argument("--q-i", type=float, nargs="+", default=[0.01, 0.1, 1.0])
    p.add_argument("--r-u", type=float, nargs="+", default=[1e-4, 1.0, 30, 100, 200, 400, 1000])
    a = p.parse_args(argv)
    if a.stage_weights:
        print(_stage_weight_table(a.q_i, a.r_u))
        return 0
    grid = [(dR, dL, dC) for dR in a.dR for dL in a.dL for dC in a.dC]
    work = [(a.scenario, c, unc) for unc in grid for c in CONTROLLERS]
    with ProcessPoolExecutor(max_workers=a.jobs) as pool:
        results = {(c, unc): r for c, unc, r in pool.map(_run, work)}
    a.out.mkdir(parents=True, exist_ok=True)
    table = _table(results, grid)
    (a.out / "table.md").write_text(table)
    serial = {f"{c} {unc}": r for (c, unc), r in results.items()}
    (a.out / "results.json").write_text(json.dumps(serial, indent=1) + "\n")
    _heatmap(results, a.dR, a.dL, a.dC, a.out / "heatmap.png")
    print(table)
    print(f"written {a.out}/table.md, results.json, heatmap.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
