"""Per-step cost of each controller over a whole scenario (not a timed test).

    .venv/bin/python benchmarks/bench_controller.py [--scenario single-dg-harmonic] [--repeat 3]

Times, per control step: the GP update + prediction, the controller's command (preview,
re-tightening of the constraints, QP update, solve, feedback: ``command``) in wall time
and in CPU time of the thread (what the step itself costs: on a shared machine the wall
time's p99 is mostly the scheduler), the call into the solver (DAQP by default,
options.solver; its data update included), the bookkeeping after the command
(``finish_step``) and the plant step; prints median, p99 and max in microseconds. The
goal is p99 <= 250 us (one sampling period) and median <= 100 us for the command.

``replay``: the controller inputs of the first run fed again to fresh controllers
(``--repeat`` times, the minimum per step): the step's own CPU cost without the plant,
the GP and the machine's other load between the steps (docs/realtime.md "The controller
step").
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import time

import numpy as np

from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.control.base import ControllerInput
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator


def stats(a) -> str:
    a = np.asarray(a)
    return f"{np.median(a):8.1f} {np.percentile(a, 99):8.1f} {a.max():9.1f}"


def run(kind: str, scenario: str, refit_mode: str):
    sc = load_scenario(scenario)
    sim = make_simulator(sc, seed=0)
    dg = sim.dg_names[0]
    settings = default_settings([dg], kind)[dg]
    settings["gp_estimator"]["refit_mode"] = refit_mode
    st = build_dg_stack(kind, sc, dg, settings)
    t_gp, t_ctrl, t_cpu, t_qp, t_post, t_plant, inputs = [], [], [], [], [], [], []
    est = None
    pc, cpu = time.perf_counter, time.thread_time
    for k in range(sim.n_steps):
        m = sim.measure()[dg]
        inp = ControllerInput(k, m.t, m.x, m.i_o_dq, st.reference(m.t), est)
        t0, c0 = pc(), cpu()
        out = st.controller.command(inp)
        t1, c1 = pc(), cpu()
        st.controller.finish_step()
        t_post.append((pc() - t1) * 1e6)
        inputs.append(copy.deepcopy(inp))
        t_gp0 = pc()
        est = st.estimator.make_step(k, m.i_o_dq)
        t2 = pc()
        sim.make_step({dg: out.u})
        t3 = pc()
        t_ctrl.append((t1 - t0) * 1e6)
        t_cpu.append((c1 - c0) * 1e6)
        t_gp.append((t2 - t_gp0) * 1e6)
        t_plant.append((t3 - t2) * 1e6)
        t_qp.append(out.qp_time_us)
    close = getattr(st.estimator, "close", None)
    if close:
        close()
    return (t_gp, t_ctrl, t_cpu, t_qp, t_post, t_plant), inputs


def replay(kind: str, scenario: str, inputs, repeat: int) -> tuple[np.ndarray, np.ndarray]:
    """CPU time [us] of each command and each finish_step of ``inputs`` through a fresh
    controller, the minimum over ``repeat`` replays."""
    sc = load_scenario(scenario)
    dg = sc.dg_names[0]
    settings = default_settings([dg], kind)[dg]
    best = best_post = None
    cpu = time.thread_time_ns
    for _ in range(repeat):
        ctrl = build_dg_stack(kind, sc, dg, settings, with_estimator=False).controller
        t = np.empty(len(inputs))
        t_post = np.empty(len(inputs))
        for i, inp in enumerate(inputs):
            c0 = cpu()
            ctrl.command(inp)
            c1 = cpu()
            ctrl.finish_step()
            t[i], t_post[i] = c1 - c0, cpu() - c1
        best = t if best is None else np.minimum(best, t)
        best_post = t_post if best_post is None else np.minimum(best_post, t_post)
    return best / 1e3, best_post / 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="single-dg-harmonic")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--refit-mode",
        default="sync",
        choices=("sync", "thread", "process"),
        help="sync (default): the GP's hyperparameter fits run inside its step, so "
        "each part is timed alone (the fits show as the GP's max); thread: as "
        "shipped in-process, the fits share the interpreter with the control step; "
        "process: the fits in a worker process",
    )
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load {' '.join(f'{v:.2f}' for v in os.getloadavg())}; scenario {args.scenario}; "
        f"{args.repeat} runs each; "
        f"GP refit_mode {args.refit_mode}"
    )
    print(f"{'controller':10s} {'part':22s} {'median':>8s} {'p99':>8s} {'max':>9s}  [us]")
    for kind in ("lrmpc", "rmpc", "mpc", "pi"):
        acc = [[], [], [], [], [], []]
        inputs = None
        for _ in range(args.repeat):
            times, captured = run(kind, args.scenario, args.refit_mode)
            inputs = inputs or captured
            for a, b in zip(acc, times, strict=True):
                a.extend(b)
        gp, ctrl, ctrl_cpu, qp, post, plant = acc
        total = np.asarray(gp) + np.asarray(ctrl) + np.asarray(post)
        print(f"{kind:10s} {'GP update+predict':22s} {stats(gp)}")
        print(f"{'':10s} {'controller command':22s} {stats(ctrl)}")
        print(f"{'':10s} {'  its CPU time':22s} {stats(ctrl_cpu)}")
        if kind != "pi":
            print(f"{'':10s} {'  of which the solver':22s} {stats(qp)}")
        print(f"{'':10s} {'then finish_step':22s} {stats(post)}")
        print(f"{'':10s} {'GP + controller':22s} {stats(total)}")
        print(f"{'':10s} {'plant step':22s} {stats(plant)}")
        command_cpu, post_cpu = replay(kind, args.scenario, inputs, 5)
        print(f"{'':10s} {'replay: command CPU':22s} {stats(command_cpu)}")
        print(f"{'':10s} {'replay: finish CPU':22s} {stats(post_cpu)}")


if __name__ == "__main__":
    main()
