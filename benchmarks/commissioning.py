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

``--network four-dg-droop``: a droop network instead, lrmpc on every DG with the model
nominal, at dL +20 %, at dC +10 % and at both (what the commissioning run estimates
there), each with lrmpc's ripple input and without it (``mpc.harmonic_compensation``),
lrmpc at both with the nominal model's K (patched in the worker), and mpc and rmpc at the
nominal model and at both: which part of the moved model changes the network's
distortion (docs/preview.md section 7).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from lrmpc_ros.apps.orchestrator.commissioning import MODEL_KEYS
from lrmpc_ros.apps.reproduce.paper_tables import TABLE_II_CASES

SCENARIOS = ("single-dg-harmonic", "single-dg-cpl", *TABLE_II_CASES, "table3-5-7-11-thd38")


#: --network: the models (dR, dL, dC) and the ripple input settings compared
NETWORK_MODELS = ((0.0, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, 0.1), (0.0, 0.2, 0.1))
NETWORK_RIPPLE = ("lrmpc", "none")


def _summary(
    scenario_name: str, model, extra: dict, controller: str = "lrmpc"
) -> tuple[dict, list[str]]:
    """One in-process run of ``controller`` (lrmpc-reproduce's runner), every DG's model at
    ``model`` (dR, dL, dC) and the settings ``extra``: (its summary, the DGs)."""
    from lrmpc_ros.apps.reproduce.jobs import Job
    from lrmpc_ros.apps.reproduce.workers import run_job

    overrides = {**dict(zip(MODEL_KEYS, (float(v) for v in model), strict=True)), **extra}
    job = Job(scenario_name, controller, overrides=tuple(sorted(overrides.items())))
    result = run_job(job)
    if result["error"]:
        raise RuntimeError(f"{job.label}: {result['error']}")
    s = result["summary"]
    return s, sorted(s["dgs"])


def _run(scenario_name: str, model, estimate: bool) -> dict:
    """One in-process lrmpc run of a single-DG scenario with the model at ``model``
    (dR, dL, dC): the DG's summary."""
    s, dgs = _summary(scenario_name, model, {"mpc.lrmpc_filter_estimate": estimate})
    if len(dgs) != 1:
        raise ValueError(f"{scenario_name}: a single-DG scenario is needed")
    return {"status": s["status"], **s["dgs"][dgs[0]]}


def _keep_nominal_gain():
    """Until the returned function is called, rmpc / lrmpc's K in this (worker) process is
    the one of the nominal model whatever ``mpc.model_d*_rel`` says (the model, its tube
    and the rest still move)."""
    from dataclasses import replace

    from lrmpc_ros.control import tube_controller as tc
    from lrmpc_ros.control.parameter_estimate import filter_parameters

    searched = tc.ancillary_gain

    def nominal_gain(p, cfg, room_share=tc.TUBE_ROOM_SHARE):
        theta = [getattr(cfg, name) for name in tc.MODEL_FILTER_FIELDS]
        nominal = filter_parameters(p, [1.0 / (1.0 + t) - 1.0 for t in theta])
        unmoved = replace(cfg, **dict.fromkeys(tc.MODEL_FILTER_FIELDS, 0.0))
        return searched(nominal, unmoved, room_share)

    tc.ancillary_gain = nominal_gain
    return lambda: setattr(tc, "ancillary_gain", searched)


def _network_run(args) -> dict:
    scenario_name, controller, model, ripple = args
    restore = None
    if controller == "lrmpc, nominal K":
        restore, controller = _keep_nominal_gain(), "lrmpc"
    extra = {"mpc.harmonic_compensation": ripple} if controller == "lrmpc" else {}
    try:
        s, dgs = _summary(scenario_name, model, extra, controller)
    finally:
        if restore is not None:
            restore()
    thd = [s["dgs"][dg]["thd_percent"] for dg in dgs]
    fallbacks = sum(s["dgs"][dg]["fallbacks"] for dg in dgs)
    return {
        "controller": args[1],
        "model": model,
        "ripple": ripple if args[1].startswith("lrmpc") else "-",
        "status": s["status"],
        "thd": thd,
        "fb": fallbacks,
    }


def network_table(scenario_name: str, jobs: int) -> str:
    """THD per DG of lrmpc at :data:`NETWORK_MODELS` x :data:`NETWORK_RIPPLE` on a
    network, and of mpc (its LQR: no search) and rmpc (the robust K searched at the
    model) at the nominal model and at both parameters moved."""
    cases = [(scenario_name, "lrmpc", m, r) for m in NETWORK_MODELS for r in NETWORK_RIPPLE]
    cases.append((scenario_name, "lrmpc, nominal K", NETWORK_MODELS[-1], "lrmpc"))
    for controller in ("mpc", "rmpc"):
        cases += [(scenario_name, controller, m, "-") for m in NETWORK_MODELS[::3]]
    with ProcessPoolExecutor(jobs) as pool:
        runs = list(pool.map(_network_run, cases))
    lines = [
        f"{scenario_name}, every DG the same controller and model, seed 0",
        "",
        "| controller | model dR, dL, dC [%] | ripple input | status | THD per DG [%] | "
        "fallbacks |",
        "|---|---|---|---|---|---|",
    ]
    for r in runs:
        model = ", ".join(f"{100 * v:+.0f}" for v in r["model"])
        thd = " / ".join(f"{v:.3f}" for v in r["thd"])
        lines.append(
            f"| {r['controller']} | {model} | {r['ripple']} | {r['status']} | {thd} | {r['fb']} |"
        )
    return "\n".join(lines)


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
    ap.add_argument("--network", metavar="SCENARIO", help="a droop network (module docstring)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    if args.network:
        print(network_table(args.network, args.jobs))
        return 0
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(commission, args.scenarios))
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
