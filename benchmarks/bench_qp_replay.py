"""Replay of the QPs of an actual run: every solver and formulation on the same steps.

    .venv/bin/python benchmarks/bench_qp_replay.py [--scenario single-dg-harmonic]
        [--controller lrmpc] [--repeat 3] [--reference-every 1]

Captures the step data d of every controller step of an in-process run of the scenario
(the whole run: GP, reference, plant), then replays the same sequence of d through a
fresh QP of the same design for each configuration, in order (so warm starts and
active sets evolve as in the loop). Reported per configuration: the solver's own solve
time and the wall time of update + solve (median, p99, max), iterations (median, p99,
max), steps not accepted, and the largest |u - u_ref| [V] of the applied input
u = u~*_0 + K (x_t - x~*_0) against the exact solution of the sparse QP
(test/reference/qp_reference.py: Clarabel at tolerances of 1e-12).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.tube.qp import TubeQP
from lrmpc_ros.tube.step_data import StepData
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from reference.qp_reference import NotSolved, exact_solution  # noqa: E402

CONFIGS = (
    ("DAQP condensed", {"solver": "daqp", "formulation": "condensed"}),
    ("OSQP condensed", {"solver": "osqp", "formulation": "condensed"}),
    ("OSQP sparse", {"solver": "osqp", "formulation": "sparse"}),
)


def capture(scenario: str, kind: str):
    """(TubeMPC of the run's controller, D (steps, |d|)) of an in-process run."""
    sc = load_scenario(scenario)
    sim = make_simulator(sc, seed=0)
    dg = sim.dg_names[0]
    settings = default_settings([dg], kind)[dg]
    settings["gp_estimator"]["refit_mode"] = "sync"
    st = build_dg_stack(kind, sc, dg, settings)
    mpc = st.controller.mpc
    D, est = [], None
    for k in range(sim.n_steps):
        m = sim.measure()[dg]
        out = st.controller.make_step(
            ControllerInput(k, m.t, m.x, m.i_o_dq, st.reference(m.t), est)
        )
        D.append(mpc.step_data.d.copy())
        est = st.estimator.make_step(k, m.i_o_dq)
        sim.make_step({dg: out.u})
    close = getattr(st.estimator, "close", None)
    if close:
        close()
    return mpc, np.array(D)


def applied_input(design, x, x_nom_0, u_nom_0):
    return u_nom_0 + design.K @ (x - x_nom_0)


def reference_inputs(mpc, D, every: int):
    """{step: u_ref [V]} of the reference solutions of the sparse QP."""
    ds, qp, data = mpc.design, mpc.qp, mpc.step_data
    out = {}
    for k in range(0, D.shape[0], every):
        x, *rest = data.split(D[k])
        q, lo, up, _ = qp.sparse_vectors(x, *rest)
        try:
            z = exact_solution(qp.P, q, qp.A, lo, up)
        except NotSolved:
            continue
        X, U = qp.layout.unscale(z)
        out[k] = applied_input(ds, x, X[0], U[0])
    return out


def replay(mpc, D, options):
    ds = mpc.design
    data = StepData(ds.n, ds.p, ds.q, ds.N, ds.hw_ref)
    qp = TubeQP(ds, data, options)
    solve_us, wall_us, iters, U = [], [], [], []
    rejected = 0
    pc = time.perf_counter
    for d in D:
        t0 = pc()
        qp.update(d)
        sol = qp.solve()
        wall_us.append((pc() - t0) * 1e6)
        solve_us.append(sol.qp_time_us)
        iters.append(sol.iterations)
        if sol.accepted:
            U.append(applied_input(ds, d[: ds.n], sol.x_nom_0, sol.u_nom_0))
        else:
            rejected += 1
            U.append(np.full(ds.m, np.nan))
            qp.cold_start()
    return np.array(solve_us), np.array(wall_us), np.array(iters), np.array(U), rejected


def stats(a) -> str:
    return f"{np.median(a):7.1f} {np.percentile(a, 99):7.1f} {a.max():8.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single-dg-harmonic")
    ap.add_argument("--controller", default="lrmpc", choices=("lrmpc", "rmpc", "mpc"))
    ap.add_argument("--repeat", type=int, default=3, help="replays per configuration")
    ap.add_argument("--reference-every", type=int, default=1)
    args = ap.parse_args()
    mpc, D = capture(args.scenario, args.controller)
    u_ref = reference_inputs(mpc, D, args.reference_every)
    ref_steps = np.array(sorted(u_ref))
    U_ref = np.array([u_ref[k] for k in ref_steps])
    print(
        f"{args.scenario} / {args.controller}: {D.shape[0]} captured steps, "
        f"{len(ref_steps)} with a reference solution; load "
        f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}; {args.repeat} replays each"
    )
    print(
        f"{'':16s} {'solve [us] median':>17s} {'p99':>7s} {'max':>8s} | "
        f"{'update+solve [us]':>17s} {'p99':>7s} {'max':>8s} | {'iterations':>10s} "
        f"{'p99':>5s} {'max':>5s} | rejected | max |u - u_ref| [V]"
    )
    for label, choice in CONFIGS:
        options = dataclasses.replace(mpc.options, **choice)
        runs = [replay(mpc, D, options) for _ in range(args.repeat)]
        solve = np.concatenate([r[0] for r in runs])
        wall = np.concatenate([r[1] for r in runs])
        iters = runs[0][2]
        err = np.abs(runs[0][3][ref_steps] - U_ref)
        err_max = float(np.nanmax(err)) if np.isfinite(err).any() else float("nan")
        print(
            f"{label:16s} {stats(solve):>33s} | {stats(wall):>33s} | {np.median(iters):10.0f} "
            f"{np.percentile(iters, 99):5.0f} {iters.max():5d} | {runs[0][4]:8d} | {err_max:.1e}"
        )


if __name__ == "__main__":
    main()
