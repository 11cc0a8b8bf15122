"""SE vs harmonic kernel (and mean handling, window length) on synthetic dq load currents.

    .venv/bin/python benchmarks/gp_kernel_comparison.py [--steps N]

Load current (lrmpc_ros.gp.synthetic.switching_scenario): 460 A peak at pf 0.9 plus 5th,
7th (both at 6 f in dq), 11th, 13th (12 f) harmonics, THD 37.8 %, measurement noise
0.1 A rms (0.01 A^2); at half time a switching event (fundamental 460 -> 560 A, pf 0.85,
harmonic currents +30 %). Scenarios: f = 60 Hz (the kernel's f_0) and f = 59.5 Hz (a
droop-shifted frequency: the ripple at 357 Hz, the kernel still assumes 360 Hz).

Metrics, on the steady segments (from step 700, after two refits, to the event, and
from event + 250 to the end; errors against the *measured* current):
rms1/rms6: rms error of the 1- and 6-step-ahead mean [A] (d and q pooled);
cov1/cov6: share of 1-/6-step errors inside the 95 % chi-square(2) ellipse;
rad1: mean 1-step radius (box half-width, d axis) [A]; dmu / drev: mean of the paper's
Delta mu and of the prediction revision (d axis) [A]; trans1/trans6: max |1-/6-step
error| in the 250 steps after the event [A]. Every run is deterministic
(refit_mode='sync'); BLAS is limited to one thread (threadpoolctl) if available.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import chi2

from lrmpc_ros.gp import GPConfig, GPLoadEstimator
from lrmpc_ros.gp.synthetic import switching_scenario

Q = chi2.ppf(0.95, 2)


def evaluate(y: np.ndarray, preds, H: int, t0: int, t_event: int):
    n = len(y)
    steady = np.r_[t0 : t_event - H, t_event + 250 : n - H]
    trans = np.r_[t_event - 1 : t_event + 250]

    def err(h, idx):
        return np.array([y[k + h] - preds[k].mean[h - 1] for k in idx])

    def cov(h, idx):
        e = err(h, idx)
        v = np.array([preds[k].var[h - 1] for k in idx])
        return float(np.mean(np.sum(e * e / v, axis=1) <= Q))

    e1, eH = err(1, steady), err(H, steady)
    return {
        "rms1": float(np.sqrt(np.mean(e1**2))),
        "rmsH": float(np.sqrt(np.mean(eH**2))),
        "cov1": cov(1, steady),
        "covH": cov(H, steady),
        "rad1": float(np.mean([preds[k].radius[0, 0] for k in steady])),
        "dmu": float(np.mean([preds[k].dmu[0] for k in steady])),
        "drev": float(np.mean([preds[k].dmu_revision[0] for k in steady])),
        "trans": float(np.max(np.abs(err(1, trans)))),
        "transH": float(np.max(np.abs(err(H, trans[:-H])))),
    }


def run(cfg: GPConfig, y: np.ndarray):
    with GPLoadEstimator(cfg) as est:
        t = time.perf_counter()
        preds = [est.make_step(k, y[k]) for k in range(len(y))]
        dt = time.perf_counter() - t
    return preds, dt


def hold_baseline(y: np.ndarray, H: int, t0: int, t_event: int):
    """Feed-forward of the last measured current (no prediction)."""
    n = len(y)
    steady = np.r_[t0 : t_event - H, t_event + 250 : n - H]
    e1 = y[steady + 1] - y[steady]
    eH = y[steady + H] - y[steady]
    trans = np.r_[t_event - 1 : t_event + 250]
    return {
        "rms1": float(np.sqrt(np.mean(e1**2))),
        "rmsH": float(np.sqrt(np.mean(eH**2))),
        "trans": float(np.max(np.abs(y[trans + 1] - y[trans]))),
        "transH": float(np.max(np.abs(y[trans[:-H] + H] - y[trans[:-H]]))),
    }


METHODS = [
    ("SE, zero mean (paper)", dict(kernel="se", mean="zero")),
    ("SE, window mean", dict(kernel="se", mean="window")),
    ("SE, GLS constant (default)", dict(kernel="se")),
    ("harmonic, GLS constant", dict(kernel="harmonic")),
    ("harmonic, no envelope", dict(kernel="harmonic", envelope=False)),
    ("harmonic, window mean", dict(kernel="harmonic", mean="window")),
    ("harmonic, zero mean", dict(kernel="harmonic", mean="zero")),
    ("SE, change point 10 sigma", dict(kernel="se", changepoint_sigma=10.0)),
    ("harmonic, change point 10 sigma", dict(kernel="harmonic", changepoint_sigma=10.0)),
]


def fmt(v, w=7, p=2):
    return f"{v:{w}.{p}f}" if v is not None else " " * (w - 1) + "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2400)
    a = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    n, H = a.steps, 6
    t_event = n // 2
    for f in (60.0, 59.5):
        y, _ = switching_scenario(n_steps=n, f=f, seed=1)
        print(f"\n## f = {f} Hz (ripple {6 * f:.0f} / {12 * f:.0f} Hz in dq), n = 48, H = {H}\n")
        print("| method | rms1 | rms6 | cov1 | cov6 | rad1 | dmu | drev | trans1 | trans6 |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        b = hold_baseline(y, H, 700, t_event)
        print(
            f"| hold last sample | {fmt(b['rms1'])} | {fmt(b['rmsH'])} | - | - | - | - | - "
            f"| {fmt(b['trans'], p=1)} | {fmt(b['transH'], p=1)} |"
        )
        for name, kw in METHODS:
            preds, _ = run(GPConfig(refit_mode="sync", **kw), y)
            r = evaluate(y, preds, H, 700, t_event)
            print(
                f"| {name} | {fmt(r['rms1'])} | {fmt(r['rmsH'])} | {fmt(r['cov1'], p=3)} | "
                f"{fmt(r['covH'], p=3)} | {fmt(r['rad1'])} | {fmt(r['dmu'], p=1)} | "
                f"{fmt(r['drev'], p=2)} | {fmt(r['trans'], p=1)} | {fmt(r['transH'], p=1)} |"
            )
    y, _ = switching_scenario(n_steps=n, f=60.0, seed=1)
    print("\n## window length n (f = 60 Hz, GLS constant mean)\n")
    print("| kernel | n | rms1 | rms6 | cov1 | cov6 | trans | run time [s] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for kernel in ("se", "harmonic"):
        for w in (16, 32, 48, 64, 96):
            preds, dt = run(GPConfig(refit_mode="sync", kernel=kernel, window=w), y)
            r = evaluate(y, preds, H, 700, t_event)
            print(
                f"| {kernel} | {w} | {fmt(r['rms1'])} | {fmt(r['rmsH'])} | "
                f"{fmt(r['cov1'], p=3)} | {fmt(r['covH'], p=3)} | {fmt(r['trans'], p=1)} | "
                f"{dt:.2f} |"
            )


if __name__ == "__main__":
    main()
