"""The predictor study of lrmpc's preview (docs/preview.md): which mean of the load current.

    python benchmarks/bench_preview.py [--jobs 2] [--only PATTERN] [--skip-thd]

1. Prediction errors in closed loop: every shipped scenario runs with the shipped lrmpc
   (in-process); on its recorded load current (dg1) each predictor forecasts the samples
   k+1..k+N+1 from the samples up to k, and the rms error per offset h over the THD
   window is printed for d and q [A]: ``hold`` (i_o(k)), ``periodic`` (the shipped
   :class:`~lrmpc_ros.control.preview.PeriodicPredictor`), ``ar12`` (an online least-squares
   AR(12) with intercept on the last 96 samples, refitted every step; a reference here,
   not shipped), ``gp`` (the shipped GP estimator with config/gp_estimator.yaml, refit
   ``sync``: same numbers as in the loop).
2. THD, W-hat_1 coverage and the mean v_d tube margin of lrmpc per ``mpc.lrmpc_preview``
   (auto, ar, periodic, gp, hold) on every shipped scenario, beside the golden run of
   main (test/golden/runs: main's GP mean with the trapezoid conversion).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MEANS = ("auto", "ar", "periodic", "gp", "hold")
N = 5


def scenarios() -> list[str]:
    return sorted(p.stem for p in (ROOT / "config" / "scenarios").glob("*.yaml"))


def _run(scenario: str, overrides: dict):
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from lrmpc_ros.apps.results.summary import summarize
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(scenario)
    settings = default_settings(sc.dg_names, "lrmpc")
    for dg in settings:
        settings[dg]["lrmpc"].update(overrides)
    rec, timing = run_inprocess(sc, "lrmpc", 0, settings=settings, progress=False)
    return sc, settings, rec, summarize(rec, **timing)


def _ar_forecasts(y: np.ndarray, k: int, order: int = 12, n_fit: int = 96) -> np.ndarray:
    """(N+1,) forecasts of y[k+1..k+N+1] by an AR(order) with intercept fitted by least
    squares on y[k-n_fit+1..k]."""
    seg = y[k - n_fit + 1 : k + 1]
    X = np.column_stack(
        [seg[order - 1 - i : len(seg) - 1 - i] for i in range(order)] + [np.ones(n_fit - order)]
    )
    coef, *_ = np.linalg.lstsq(X, seg[order:], rcond=None)
    hist = list(seg[::-1][:order])
    out = []
    for _ in range(N + 1):
        v = float(np.dot(coef[:order], hist[:order]) + coef[order])
        hist.insert(0, v)
        out.append(v)
    return np.array(out)


def prediction_errors(scenario: str) -> dict[str, np.ndarray]:
    """Per predictor: (N+1, 2) rms error of offsets 1..N+1 over the THD window [A]."""
    from lrmpc_ros.control.factory import make_estimator
    from lrmpc_ros.control.preview import PeriodicPredictor

    sc, settings, rec, _ = _run(scenario, {})
    d = rec.dgs["dg1"]
    i_o = d["i_o_meas"]
    t = d["t"]
    f = d["f_hz"] if "f_hz" in d else np.full(len(t), sc.dgs["dg1"].nominal.omega_0 / (2 * math.pi))
    window = rec.meta["thd_window_s"]
    n = len(t)
    T_s = sc.dgs["dg1"].nominal.T_s
    preds = {name: np.full((n, N + 1, 2), np.nan) for name in ("hold", "periodic", "ar12", "gp")}
    periodic = PeriodicPredictor(N, T_s, 6, 8.0, 5.0, 60.0)
    gp_settings = {**settings["dg1"]["gp_estimator"], "T_s": T_s, "refit_mode": "sync"}
    with make_estimator(gp_settings) as gp:
        for k in range(n):
            s, _, _ = periodic.make_step(k, i_o[k], float(f[k]))
            preds["periodic"][k] = s[2:]
            preds["hold"][k] = i_o[k]
            est = gp.make_step(k, i_o[k])  # from samples <= k: rows are k+1..
            preds["gp"][k] = est.mean[: N + 1]
            if k >= 96:
                preds["ar12"][k] = np.column_stack([_ar_forecasts(i_o[:, a], k) for a in range(2)])
    in_window = (t >= window[0]) & (t < window[1])
    out = {}
    for name, p in preds.items():
        rms = np.zeros((N + 1, 2))
        for h in range(1, N + 2):
            ks = np.nonzero(in_window[: n - h])[0]
            err = i_o[ks + h] - p[ks, h - 1]
            rms[h - 1] = np.sqrt(np.nanmean(err**2, axis=0))
        out[name] = rms
    return out


def closed_loop(args) -> tuple[str, str, dict]:
    scenario, mean = args
    _, _, _, s = _run(scenario, {"mpc.lrmpc_preview": mean})
    d = s["dgs"]["dg1"]
    return (
        scenario,
        mean,
        {
            "thd": d["thd_percent"],
            "coverage": d.get("w1_coverage"),
            "margin_v_d": d["tube"]["v_d"]["mean"],
            "fallbacks": d["fallbacks"],
        },
    )


def _golden_thd(scenario: str) -> float | None:
    f = ROOT / "test" / "golden" / "runs" / f"{scenario}__lrmpc.json"
    if not f.exists():
        return None
    data = json.loads(f.read_text())
    return data.get("summary", data)["dgs"]["dg1"]["thd_percent"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default="*")
    ap.add_argument("--skip-thd", action="store_true")
    ap.add_argument("--skip-errors", action="store_true")
    a = ap.parse_args(argv)
    names = [s for s in scenarios() if fnmatch.fnmatch(s, a.only)]
    with ProcessPoolExecutor(a.jobs) as pool:
        if not a.skip_errors:
            print("rms prediction error of offset h [A, d / q] over the THD window, dg1\n")
            print(
                "| scenario | predictor | " + " | ".join(f"h={h}" for h in range(1, N + 2)) + " |"
            )
            print("|---|---|" + "---:|" * (N + 1))
            for name, errs in zip(names, pool.map(prediction_errors, names), strict=True):
                for p in ("hold", "periodic", "ar12", "gp"):
                    e = errs[p]
                    cells = " | ".join(f"{e[h, 0]:.2f} / {e[h, 1]:.2f}" for h in range(N + 1))
                    print(f"| {name} | {p} | {cells} |", flush=True)
        if not a.skip_thd:
            jobs = [(s, m) for s in names for m in MEANS]
            res = {(s, m): r for s, m, r in pool.map(closed_loop, jobs)}
            print(
                "\nlrmpc THD [%] / w1_coverage / mean v_d margin [V] per mpc.lrmpc_preview, dg1\n"
            )
            print("| scenario | main | " + " | ".join(MEANS) + " |")
            print("|---|---:|" + "---:|" * len(MEANS))
            for s in names:
                g = _golden_thd(s)
                cells = []
                for m in MEANS:
                    r = res[(s, m)]
                    cov = "-" if r["coverage"] is None else f"{r['coverage']:.3f}"
                    cells.append(f"{r['thd']:.3f} / {cov} / {r['margin_v_d']:.0f}")
                main_thd = "-" if g is None else f"{g:.3f}"
                print(f"| {s} | {main_thd} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
