"""Wall time of the GP load-current estimator per 250 us control step, and of a refit.

    .venv/bin/python benchmarks/bench_gp.py [--steps N] [--paced-steps N] [--fits N]

Cases (synthetic 460 A, 37.8 % THD dq load current with a switching event):

* fast path: ``step`` (update + predict) with a full window, no refit (unpaced);
* slow path: a window holding a missing sample (exact GP on the valid samples);
* paced runs at the real 4 kHz rate (sleep to the next 250 us tick) with refits every
  400 steps in a worker thread / process: what the control loop sees while a fit runs
  (GIL contention in thread mode, joins if a fit is not done after 400 steps);
* refit: ``run_fit_job`` (REML, 8 chunks of the window, warm start + 2 restarts, d and q);
* the shipped settings (config/gp_estimator.yaml): CPU time of one fit (``process_time``,
  insensitive to other jobs on the machine) and its share of one core at real time
  (fit / (refit_interval T_s)).

Prints a markdown table (microseconds unless stated).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from scipy.stats import chi2

from lrmpc_ros.gp import GPConfig, GPLoadEstimator
from lrmpc_ros.gp.refit_job import FitJob, run_fit_job
from lrmpc_ros.gp.synthetic import switching_scenario

TS = 250e-6


def stats(us: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(us)), float(np.percentile(us, 99)), float(np.max(us))


def time_steps(cfg: GPConfig, y: np.ndarray, warm: int, bad_every: int = 0) -> np.ndarray:
    rows = [tuple(r) for r in y]
    out = np.empty(len(rows) - warm)
    with GPLoadEstimator(cfg) as est:
        for k in range(warm):
            est.make_step(k, rows[k])
        for k in range(warm, len(rows)):
            s = (float("nan"), rows[k][1]) if bad_every and k % bad_every == 0 else rows[k]
            t0 = time.perf_counter()
            est.make_step(k, s)
            out[k - warm] = time.perf_counter() - t0
    return out * 1e6


def time_paced(cfg: GPConfig, y: np.ndarray) -> tuple[np.ndarray, int, int]:
    rows = [tuple(r) for r in y]
    out = np.empty(len(rows))
    with GPLoadEstimator(cfg) as est:
        t_start = time.perf_counter()
        for k, r in enumerate(rows):
            t0 = time.perf_counter()
            p = est.make_step(k, r)
            out[k] = time.perf_counter() - t0
            wait = t_start + (k + 1) * TS - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
        joins = int(est.join_stats["blocked"])
    return out * 1e6, p.fit_count, joins


def time_fit(kernel: str, y: np.ndarray, repeats: int) -> np.ndarray:
    cfg = GPConfig(kernel=kernel)
    q = float(chi2.ppf(cfg.confidence, cfg.chi2_dof))
    th = cfg.theta0()
    m = cfg.n_fit
    out = []
    for r in range(repeats):
        s = 100 + 97 * r
        job = FitJob(cfg, q, y[s : s + m].copy(), np.ones((m, 2), bool), (th, th), r)
        t0 = time.perf_counter()
        res = run_fit_job(job)
        out.append(time.perf_counter() - t0)
        assert res.tables is not None
    return np.array(out) * 1e3


def shipped_fit_cost(y: np.ndarray, repeats: int) -> tuple[GPConfig, np.ndarray]:
    """(settings, CPU ms per fit) of config/gp_estimator.yaml, warm-started from the
    previous fit's hyperparameters as the scheduler does."""
    from lrmpc_ros.common.config_paths import config_dir
    from lrmpc_ros.common.params_file import node_parameters

    settings = node_parameters(config_dir() / "gp_estimator.yaml", "gp_estimator", "/dg1")
    cfg = GPConfig.from_dict({**settings, "T_s": TS})
    q = float(chi2.ppf(cfg.confidence, cfg.chi2_dof))
    theta = (cfg.theta0(), cfg.theta0())
    m = cfg.n_fit
    out = []
    for r in range(repeats):
        s = 300 + cfg.refit_interval * r
        job = FitJob(cfg, q, y[s : s + m].copy(), np.ones((m, 2), bool), theta, r)
        t0 = time.process_time()
        res = run_fit_job(job)
        out.append(time.process_time() - t0)
        theta = res.tables.thetas if res.tables is not None else theta
    return cfg, np.array(out) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--paced-steps", type=int, default=8000, help="2 s at 4 kHz")
    ap.add_argument("--fits", type=int, default=7)
    ap.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        help="BLAS threads (threadpoolctl; 0 = leave as is). Default 1, the "
        "recommended setting (OPENBLAS_NUM_THREADS=1)",
    )
    a = ap.parse_args()
    if a.blas_threads > 0:
        try:
            from threadpoolctl import threadpool_limits

            threadpool_limits(a.blas_threads)
        except ImportError:
            print("(threadpoolctl not available: BLAS threads left as is)")
    n = max(a.steps, a.paced_steps) + 500
    y, _ = switching_scenario(n_steps=n)
    print(
        f"# GP estimator timing ({platform.python_version()}, numpy {np.__version__}, "
        f"{os.cpu_count()} CPUs, load avg {os.getloadavg()[0]:.2f}, "
        f"BLAS threads {a.blas_threads or 'default'})\n"
    )
    print("| case | median | p99 | max | note |")
    print("|---|---:|---:|---:|---|")
    for kernel in ("se", "harmonic"):
        cfg = GPConfig(kernel=kernel, refit_interval=0)
        us = time_steps(cfg, y[: a.steps + 100], warm=100)
        print(
            f"| step, fast path, {kernel} | {stats(us)[0]:.1f} | {stats(us)[1]:.1f} | "
            f"{stats(us)[2]:.1f} | {len(us)} steps, H=6, n=48 |"
        )
    us = time_steps(GPConfig(refit_interval=0), y[:4100], warm=100, bad_every=40)
    print(
        f"| step, slow path (NaN in window), se | {stats(us)[0]:.1f} | {stats(us)[1]:.1f} | "
        f"{stats(us)[2]:.1f} | one NaN every 40 steps: every step downdates the tables |"
    )
    for kernel in ("se", "harmonic"):
        ms = time_fit(kernel, y, a.fits)
        print(
            f"| refit (ms), {kernel} | {np.median(ms):.1f} | - | {ms.max():.1f} | "
            f"{a.fits} fits, 384 samples, 2 axes, 3 starts |"
        )
    cfg, ms = shipped_fit_cost(y, a.fits)
    share = 100 * np.median(ms) * 1e-3 / (cfg.refit_interval * TS)
    print(
        f"| refit (CPU ms), shipped settings | {np.median(ms):.1f} | - | {ms.max():.1f} | "
        f"{cfg.kernel}, fit_window {cfg.n_fit}, {cfg.n_restarts} restarts, max_iter "
        f"{cfg.max_iter}, every {cfg.refit_interval} steps: {share:.1f} % of a core at real "
        f"time, in a {cfg.refit_mode} worker |"
    )
    for mode in ("thread", "process"):
        for kernel in ("se", "harmonic"):
            cfg = GPConfig(kernel=kernel, refit_mode=mode)
            us, fits, joins = time_paced(cfg, y[: a.paced_steps])
            over = int(np.sum(us > 250.0))
            print(
                f"| step, paced 4 kHz, refit in {mode}, {kernel} | {stats(us)[0]:.1f} | "
                f"{stats(us)[1]:.1f} | {stats(us)[2]:.1f} | {fits} fits, {over} of {len(us)} "
                f"steps > 250 us, {joins} late fits joined |"
            )


if __name__ == "__main__":
    main()
