"""Wall time of the plant simulator's step (and measure) per 250 us sampling period.

    .venv/bin/python benchmarks/bench_plant.py [--steps N]

Single DG. Cases: 'all loads on' = single-dg-cpl after 70 ms (340 kVA RL, 5th+7th
harmonic load, 500 kW constant-power load: the CPL sub-step recursion), and the linear fast
path (single-dg-harmonic after 70 ms: one matrix product per period). A delay-aware LQR
with load-current feed-forward closes the loop so the trajectory is the realistic one; only
sim.step / sim.measure are timed.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from scipy.linalg import solve_discrete_are

from lrmpc_ros.model import delay_augmented_model, steady_state
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator


def lqr_loop(p, u_init):
    M = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
    Q = np.diag([1, 1, 1e-3, 1e-3, 1e-4, 1e-4])
    R = np.eye(2) * 1e-3
    P = solve_discrete_are(M.A, M.B, Q, R)
    K = -np.linalg.solve(R + M.B.T @ P @ M.B, M.B.T @ P @ M.A)
    state = {"u": np.array(u_init, dtype=float)}

    def ctl(x, i_o):
        z_r, u_r = steady_state(M, [p.v_peak, 0.0], i_o)
        u = u_r + K @ (np.concatenate([x, state["u"]]) - z_r)
        state["u"] = u
        return u

    return ctl


def bench(name: str, t_start: float, steps: int) -> dict:
    sc = load_scenario(name)
    sc = dataclasses.replace(sc, duration=t_start + (steps + 1) * sc.T_s)
    t0 = time.perf_counter()
    sim = make_simulator(sc, seed=0)
    t_init = time.perf_counter() - t0
    ctl = lqr_loop(sim.nominal_params["dg1"], sim.u_prev["dg1"])
    while sim.t < t_start - 1e-12:
        m = sim.measure()["dg1"]
        sim.make_step({"dg1": ctl(m.x, m.i_o_dq)})
    ts, tm = np.empty(steps), np.empty(steps)
    for i in range(steps):
        a = time.perf_counter()
        m = sim.measure()["dg1"]
        b = time.perf_counter()
        u = ctl(m.x, m.i_o_dq)
        c = time.perf_counter()
        sim.make_step({"dg1": u})
        d = time.perf_counter()
        tm[i], ts[i] = b - a, d - c
    return {
        "case": name,
        "states": sim.network.n,
        "init_ms": 1e3 * t_init,
        "step_median_us": 1e6 * np.median(ts),
        "step_p99_us": 1e6 * np.percentile(ts, 99),
        "measure_median_us": 1e6 * np.median(tm),
        "measure_p99_us": 1e6 * np.percentile(tm, 99),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    rows = [
        bench("single-dg-cpl", 0.0705, args.steps),
        bench("single-dg-harmonic", 0.0705, args.steps),
    ]
    print(f"plant step wall time over {args.steps} steps (T_s = 250 us, 10 sub-steps):")
    for r in rows:
        print(
            f"  {r['case']:<20s} n={r['states']:2d}  step median {r['step_median_us']:6.1f} us"
            f"  p99 {r['step_p99_us']:6.1f} us | measure median {r['measure_median_us']:5.1f} us"
            f"  p99 {r['measure_p99_us']:5.1f} us | construction {r['init_ms']:.0f} ms"
        )


if __name__ == "__main__":
    main()
