"""Commissioning lrmpc's model at its own filter estimate (docs/preview.md section 7).

Per scenario (single-DG), three in-process lrmpc runs on the same plant, seed 0 (one
scenario's run 1 and run 2 are what ``lrmpc-launch --commission`` does, there with the
commissioning run on seed + 1):

1. the nominal model with ``mpc.lrmpc_filter_estimate`` on;
2. the model at run 1's last estimate (``mpc.model_dR_rel``, ``model_dL_rel``,
   ``model_dC_rel``), the estimate on again (now against that model);
3. the model at the plant's true filter (the scenario's ``uncertainty``).

Prints a markdown table: run 1's estimate, the THD of the three runs (with the status
and fallbacks where not ok) and run 2's estimate against its own model. The tubes at the
estimate against rmpc's on the same model are ``lrmpc-reproduce``'s section "Tube
margins at a commissioned model" (apps/reproduce/commissioned.py).

    .venv/bin/python benchmarks/commissioning.py --jobs 2
    .venv/bin/python benchmarks/commissioning.py single-dg-harmonic table3-5-7-11-thd38
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from lrmpc_ros.apps.orchestrator.commissioning import MODEL_KEYS
from lrmpc_ros.apps.reproduce.paper_tables import TABLE_II_CASES

SCENARIOS = ("single-dg-harmonic", "single-dg-cpl", *TABLE_II_CASES, "table3-5-7-11-thd38")


def _run(scenario_name: str, model, estimate: bool) -> dict:
    """One in-process lrmpc run with the model at ``model`` (dR, dL, dC): the DG's summary."""
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from lrmpc_ros.apps.results.summary import summarize
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(scenario_name)
    if len(sc.dg_names) != 1:
        raise ValueError(f"{scenario_name}: a single-DG scenario is needed")
    settings = default_settings(sc.dg_names, "lrmpc")
    dg = sc.dg_names[0]
    ctrl = settings[dg]["lrmpc"]
    ctrl.update(dict(zip(MODEL_KEYS, (float(v) for v in model), strict=True)))
    ctrl["mpc.lrmpc_filter_estimate"] = estimate
    rec, timing = run_inprocess(sc, "lrmpc", 0, settings, progress=False)
    s = summarize(rec, **timing)
    return {"status": s["status"], **s["dgs"][dg]}


def commission(scenario_name: str) -> dict:
    """The three runs of the module docstring for one scenario."""
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(scenario_name)
    unc = sc.dgs[sc.dg_names[0]].uncertainty
    truth = (unc.dR_rel, unc.dL_rel, unc.dC_rel)
    first = _run(scenario_name, (0.0, 0.0, 0.0), True)
    estimate = first["filter_estimate"]["dR_dL_dC"]
    second = _run(scenario_name, estimate, True)
    third = _run(scenario_name, truth, False)
    return {"scenario": scenario_name, "truth": truth, "runs": (first, second, third)}


def _thd(run: dict) -> str:
    text = f"{run['thd_percent']:.3f}"
    if run["status"] != "ok":
        text += f" ({run['status']}, {run['fallbacks']} fallbacks)"
    return text


def table(results) -> str:
    lines = [
        "| scenario | plant's filter dR, dL, dC [%] | run 1's estimate [%] | THD [%], "
        "nominal model | THD at run 1's estimate | THD at the true filter | run 2's "
        "estimate dL, dC [%] (against its model) |",
        "|---|---|---|---|---|---|---|",
    ]
    pct = lambda v: f"{100 * v:+.1f}"  # noqa: E731 - a local format
    for r in results:
        first, second, third = r["runs"]
        est = first["filter_estimate"]["dR_dL_dC"]
        est2 = second["filter_estimate"]["dR_dL_dC"]
        lines.append(
            f"| {r['scenario']} | {', '.join(map(pct, r['truth']))} | "
            f"{', '.join(map(pct, est))} | {_thd(first)} | {_thd(second)} | {_thd(third)} | "
            f"{pct(est2[1])}, {pct(est2[2])} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(commission, args.scenarios))
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
