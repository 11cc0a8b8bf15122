"""lrmpc with its model error previewed (``mpc.lrmpc_w2: periodic``) against the shipped
learned W_2, in-process, seed 0 (docs/preview.md section 8; not a timed test).

    .venv/bin/python benchmarks/w2_preview.py --jobs 2
    .venv/bin/python benchmarks/w2_preview.py --box           # the vertices of the box
    .venv/bin/python benchmarks/w2_preview.py --gain 0.3 0.5 0.7

Per scenario and setting: status, THD, fallbacks, the mean v_d tightening over the THD
window against rmpc's (the same plant and seed), lrmpc's w_coverage (all steps, and the
steps on its learned sets) and the share of the steps that previewed w_2. ``--set
KEY=VALUE`` adds a setting to every run (rmpc's too), e.g. the ripple envelope's
``mpc.w2_dv_pu=0.10 mpc.w2_du_pu=0.06 mpc.v_max_pu=2.05``. ``--box``: single-dg-harmonic and
single-dg-cpl on the 18 plants dR +-10 %, dL -20 / 0 / +20 %, dC -10 / 0 / +10 % (the
rmpc reference then is not run).
"""

from __future__ import annotations

import argparse
import itertools
from concurrent.futures import ProcessPoolExecutor

import yaml

from lrmpc_ros.apps.reproduce.paper_tables import TABLE_II_CASES

SINGLE_DG = ("single-dg-harmonic", "single-dg-cpl", *TABLE_II_CASES, "table3-5-7-11-thd38")
NETWORKS = ("two-dg-droop", "four-dg-droop")
BOX = list(itertools.product((-0.1, 0.1), (-0.2, 0.0, 0.2), (-0.1, 0.0, 0.1)))


def _run(args) -> dict:
    """One in-process run (lrmpc-reproduce's runner): per DG (status, THD, fallbacks, v_d
    tightening over the THD window, learned-set coverage, preview share)."""
    from lrmpc_ros.apps.reproduce.jobs import Job
    from lrmpc_ros.apps.reproduce.workers import run_job

    name, controller, overrides, plant = args
    job = Job(name, controller, uncertainty=plant, overrides=tuple(sorted(overrides.items())))
    result = run_job(job)
    if result["error"]:
        raise RuntimeError(f"{job.label}: {result['error']}")
    s = result["summary"]
    dgs = {}
    for dg in sorted(s["dgs"]):
        d = s["dgs"][dg]
        dgs[dg] = {
            "thd": d["thd_percent"],
            "fallbacks": d["fallbacks"],
            "v_d": d["tube"]["v_d"]["mean_thd_window"],
            "coverage": d.get("w_coverage_learned"),
            "w_coverage": d.get("w_coverage"),
            "preview": d.get("w2_preview_share"),
        }
    return {"status": s["status"], "dgs": dgs}


def _settings(mode: str, gain: float) -> dict:
    out = {"mpc.lrmpc_w2": mode}
    if mode == "periodic":
        out["mpc.lrmpc_w2_preview_gain"] = gain
    return out


def _cell(run: dict, reference: dict | None) -> list[str]:
    worst = max(run["dgs"].values(), key=lambda d: d["thd"])
    ratio = "-"
    if reference is not None:
        ratio = f"{worst['v_d'] / reference['dgs'][next(iter(reference['dgs']))]['v_d']:.3f}"
    preview = "-" if worst["preview"] is None else f"{worst['preview']:.2f}"
    return [
        run["status"],
        f"{worst['thd']:.3f}",
        str(sum(d["fallbacks"] for d in run["dgs"].values())),
        f"{worst['v_d']:.1f}",
        ratio,
        f"{worst['w_coverage']:.4f} / {worst['coverage']:.4f}",
        preview,
    ]


HEADER = (
    "| scenario | plant dR, dL, dC | setting | status | THD [%] (worst DG) | fallbacks | "
    "v_d tightening [V] | / rmpc's | w_coverage all / learned sets | share previewed |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=None)
    ap.add_argument("--gain", type=float, nargs="+", default=[0.5])
    ap.add_argument("--box", action="store_true", help="the box's vertices (module docstring)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)
    common = {k: yaml.safe_load(v) for k, _, v in (kv.partition("=") for kv in a.set)}
    if a.jobs < 1:
        ap.error("--jobs must be >= 1")
    settings = [("learned", 0.0)] + [("periodic", g) for g in a.gain]
    if a.box:
        names = a.scenarios or ["single-dg-harmonic", "single-dg-cpl"]
        plants = BOX
    else:
        names = a.scenarios or [*SINGLE_DG, *NETWORKS]
        plants = [None]
    cases, keys = [], []
    for name in names:
        for plant in plants:
            if not a.box:
                cases.append((name, "rmpc", dict(common), plant))
                keys.append((name, plant, "rmpc"))
            for mode, gain in settings:
                cases.append((name, "lrmpc", {**common, **_settings(mode, gain)}, plant))
                keys.append((name, plant, (mode, gain)))
    with ProcessPoolExecutor(a.jobs) as pool:
        runs = dict(zip(keys, pool.map(_run, cases), strict=True))
    print(HEADER)
    for name in names:
        for plant in plants:
            reference = runs.get((name, plant, "rmpc"))
            where = "shipped" if plant is None else ", ".join(f"{100 * v:+.0f}" for v in plant)
            for mode, gain in settings:
                label = mode if mode == "learned" else f"periodic, gain {gain:g}"
                cells = _cell(runs[(name, plant, (mode, gain))], reference)
                print(f"| {name} | {where} | {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
