"""Per-step cost of lrmpc_ros.tube.TubeMPC (re-tightening + QP update + solve + feedback).

Usage: .venv/bin/python benchmarks/bench_tube.py [--steps 3000] [--seed 0]
    [--solver daqp|osqp|all]

Cases: a random 6-state / 2-input / 2-disturbance system, and the delay-augmented LC
filter of the project (6 states, volts and amperes). Every step gets a new state, new
learned half-widths (LRMPC re-tightening) and a new disturbance-mean sequence. Reported
per solver (DAQP on the condensed QP, OSQP on the condensed and on the sparse QP):
median / p90 / p99 of the wall time of ``make_step`` (measured outside it), the solver's
own solve time, its iterations, and the input error against a high-accuracy solve of
the same sparse QP (Clarabel at 1e-12, test/reference/qp_reference.py) on a subset of
the steps.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from lrmpc_ros.model import delay_augmented_model, steady_state
from lrmpc_ros.tube import Box, BoxDisturbance, Constraints, TubeMPC, TubeMPCOptions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from reference.qp_reference import exact_solution  # noqa: E402

SOLVERS = {
    "daqp": {"solver": "daqp", "formulation": "condensed"},
    "osqp condensed": {"solver": "osqp", "formulation": "condensed"},
    "osqp sparse": {"solver": "osqp", "formulation": "sparse"},
}


def random_case(seed):
    rng = np.random.default_rng(seed)
    n, m, q = 6, 2, 2
    while True:
        A = rng.normal(size=(n, n)) / np.sqrt(n)
        A *= 1.02 / np.max(np.abs(np.linalg.eigvals(A)))  # slightly unstable
        B = rng.normal(size=(n, m))
        if (
            np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)]))
            == n
        ):
            break
    E = rng.normal(size=(n, q)) * 0.5
    C = np.eye(n)[:m]
    model = {"A": A, "B": B, "E": E, "C": C}
    cons = Constraints(Box.symmetric(np.full(n, 10.0)), Box.symmetric(np.full(m, 3.0)))
    dist = BoxDisturbance([0.05, 0.05], L2=0.01)

    def data(k, x):
        r = np.array([np.sin(0.01 * k), 0.5])
        wbar = 0.1 * np.array([[np.sin(0.05 * (k + j)), np.cos(0.05 * (k + j))] for j in range(5)])
        h1 = 0.05 * (0.6 + 0.4 * np.sin(0.02 * k)) * np.ones(q)
        return r, wbar, h1

    def plant(x, u, k, wbar, h1):
        return (
            A @ x + B @ u + E @ (wbar[0] + rng.uniform(-1, 1, q) * h1) + rng.uniform(-0.01, 0.01, n)
        )

    return model, cons, dist, np.eye(n), 0.1 * np.eye(m), np.zeros(n), data, plant


def lc_case(seed):
    rng = np.random.default_rng(seed)
    mdl = delay_augmented_model(1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6)
    umax = 2000 / np.sqrt(3)
    cons = Constraints(
        Box([-650, -650, -1500, -1500, -umax, -umax], [650, 650, 1500, 1500, umax, umax]),
        Box([-umax, -umax], [umax, umax]),
    )
    dist = BoxDisturbance([20.0, 20.0], L2=np.array([15.0, 15.0, 15.0, 15.0, 0.0, 0.0]))
    sx = np.array([490, 490, 300, 300, 490, 490.0])
    vref = np.array([489.9, 0.0])

    def load(k):
        return np.array([300.0, -100.0]) + 60.0 * np.array(
            [np.sin(2 * np.pi * 0.01 * k), np.cos(2 * np.pi * 0.01 * k)]
        )

    def data(k, x):
        wbar = np.array([load(k + j) for j in range(5)])
        h1 = np.full(2, 10.0 + 5.0 * np.sin(0.03 * k))
        return vref, wbar, h1

    def plant(x, u, k, wbar, h1):
        return mdl.A @ x + mdl.B @ u + mdl.E @ (load(k) + rng.uniform(-1, 1, 2) * h1)

    x0 = steady_state(mdl, vref, load(0))[0]
    return (
        mdl,
        cons,
        dist,
        np.diag([1, 1, 0.1, 0.1, 0, 0]) / sx**2,
        0.1 * np.eye(2) / 490**2,
        x0,
        data,
        plant,
    )


def reference_u(ctrl, x, r, wbar, h1):
    q, lo, up, _ = ctrl.qp.sparse_vectors(*ctrl.step_data.parse(x, r, wbar, h1))
    z = exact_solution(ctrl.qp.P, q, ctrl.qp.A, lo, up)
    X, U = ctrl.qp.layout.unscale(z)
    return U[0] + ctrl.K @ (x - X[0])


def run(name, case, opts, steps, seed):
    model, cons, dist, Q, R, x0, data, plant = case(seed)
    t0 = time.perf_counter()
    ctrl = TubeMPC(model, cons, dist, N=5, Q=Q, R=R, options=TubeMPCOptions(**opts))
    setup_s = time.perf_counter() - t0
    x = x0.copy()
    wall, solve, iters, errs = [], [], [], []
    uscale = np.max(np.abs(cons.u.hi))
    for k in range(steps):
        r, wbar, h1 = data(k, x)
        t = time.perf_counter_ns()
        res = ctrl.make_step(x, r, wbar, h1)
        wall.append((time.perf_counter_ns() - t) / 1e3)
        solve.append(res.qp_time_us)
        iters.append(res.iterations)
        if k % max(1, steps // 40) == 0 and res.status == "optimal":
            errs.append(np.max(np.abs(res.u - reference_u(ctrl, x, r, wbar, h1))) / uscale)
        x = plant(x, res.u, k, wbar, h1)
    w = np.array(wall[50:])
    nz, nrow, nnzP, nnzA = ctrl.qp_size
    rep = ctrl.mrpi.report if ctrl.mrpi is not None else None
    tube = f"s={rep.s} alpha={rep.alpha:.2e} m={rep.m}" if rep else "no tube"
    print(f"{name:50s} setup {setup_s:5.2f}s  sparse QP {nz:3d} var {nrow:3d} rows  {tube}")
    print(
        f"{'':50s} step  median {np.median(w):6.1f} us  p90 {np.percentile(w, 90):6.1f}  "
        f"p99 {np.percentile(w, 99):6.1f}  | solver median {np.median(solve[50:]):5.1f} us  "
        f"iters median {np.median(iters[50:]):.0f} max {np.max(iters)}  | "
        f"max |u - u_ref| / u_max {max(errs) if errs else float('nan'):.1e}  {ctrl.status_counts}"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", default="all", choices=("all", *SOLVERS))
    a = ap.parse_args()
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    solvers = SOLVERS if a.solver == "all" else {a.solver: SOLVERS[a.solver]}
    for name, case in (("random n=6 m=2", random_case), ("LC filter + delay n=6 m=2", lc_case)):
        for label, opts in (
            ("tube, Omega_0 = c_S + W", {}),
            ("tube, Omega_0 = S (rpi)", {"initial_constraint": "rpi"}),
            ("tube, x~_0 = x_t", {"initial_constraint": "measured"}),
            ("nominal MPC", {"tube": False}),
        ):
            for solver, choice in solvers.items():
                run(f"{name}: {label} [{solver}]", case, {**opts, **choice}, a.steps, a.seed)


if __name__ == "__main__":
    main()
