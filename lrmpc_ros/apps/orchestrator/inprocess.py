"""The in-process run: plant, GP estimators and controllers as plain objects in one loop.

The loop is the distributed system's data flow, written out (do-mpc style):

    for k in steps:
        meas = plant.measure()                      # /dgX/measurement at step k
        u_k  = controller.step(meas_k, r, est_k)    # est_k was computed during step k-1
        est_{k+1} = estimator.step(k, meas_k.i_o)   # the GP node's work, off the critical path
        plant.step(u)                               # lockstep: advance once every DG answered

The ROS nodes run the very same cores in the very same order of data, which is why the two
modes give identical trajectories.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from lrmpc_ros.apps.orchestrator.progress import Progress
from lrmpc_ros.apps.orchestrator.record import DGRecorder, RunRecord
from lrmpc_ros.apps.orchestrator.settings import DGStack, build_dg_stack, default_settings
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.record_row import controller_row
from plant_sim_node.scenario import Scenario
from plant_sim_node.simulator import MicrogridSimulator, make_simulator


def run_inprocess(
    scenario: Scenario,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
    progress: bool = True,
) -> tuple[RunRecord, dict[str, float]]:
    """Run ``scenario`` to its end; ``settings[dg]`` are that DG's node parameters
    (None: the shipped config/ params files). A scenario with a ``network`` section (DGs
    sharing loads) runs with the droop layer: :func:`run_inprocess_network`."""
    if getattr(scenario, "network", None) is not None:
        return run_inprocess_network(scenario, controller, seed, settings, progress)
    t_start = time.perf_counter()
    sim = make_simulator(scenario, seed=seed)
    if settings is None:
        settings = default_settings(sim.dg_names, controller)
    stacks: dict[str, DGStack] = {
        dg: build_dg_stack(controller, scenario, dg, settings.get(dg, {})) for dg in sim.dg_names
    }
    recorders = {dg: DGRecorder() for dg in sim.dg_names}
    estimates: dict[str, Any] = {dg: None for dg in sim.dg_names}
    startup_s = time.perf_counter() - t_start

    bar = Progress(sim.n_steps, scenario.T_s, enabled=progress)
    t0 = time.perf_counter()
    for k in range(sim.n_steps):
        meas = sim.measure()
        commands = {}
        for dg in sim.dg_names:
            m, st = meas[dg], stacks[dg]
            r = st.reference(m.t)
            est = estimates[dg]
            out = st.controller.step(ControllerInput(k, m.t, m.x, m.i_o_dq, r, est))
            commands[dg] = out.u
            estimates[dg] = st.estimator.step(k, m.i_o_dq)
            recorders[dg].add(**controller_row(k, m.t, m, r, out, est))
        sim.step(commands)
        bar.update(k + 1)
    wall = time.perf_counter() - t0
    bar.close(sim.n_steps)

    rec = RunRecord(
        meta=run_meta(scenario, controller, "inprocess", seed),
        dgs={dg: recorders[dg].freeze() for dg in sim.dg_names},
    )
    attach_plant_log(rec, sim)
    return rec, {"wall_time_s": wall, "startup_s": startup_s}


def run_meta(scenario: Scenario, controller: str, mode: str, seed: int) -> dict[str, Any]:
    return {
        "scenario": scenario.name,
        "controller": controller,
        "mode": mode,
        "seed": int(seed),
        "T_s": float(scenario.T_s),
        "f0": float(scenario.f_0),
        "thd_window_s": [float(v) for v in scenario.thd_window],
        "thd_max_order": int(scenario.thd_max_order),
        "fine_dt": float(scenario.h_fine),
    }


def attach_plant_log(rec: RunRecord, sim: MicrogridSimulator) -> None:
    """Copy the plant's truth (noise-free states, abc waveforms, events) into the record."""
    log = sim.log
    for dg in sim.dg_names:
        n = len(rec.dgs[dg]["t"])
        rec.dgs[dg]["x_true"] = np.asarray(log.x[dg])[:n]
        rec.dgs[dg]["violation"] = np.asarray(log.violation[dg])[:n]
        rec.fine[f"{dg}.v_abc"] = np.asarray(log.v_abc[dg])
        rec.fine[f"{dg}.i_o_abc"] = np.asarray(log.i_o_abc[dg])
    rec.fine["t"] = np.asarray(log.t_fine)
    rec.events = [(float(t), str(s)) for t, s in log.events]


def run_inprocess_network(
    scenario: Scenario,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
    progress: bool = True,
    droop_files=None,
    run_estimator: bool | None = None,
) -> tuple[RunRecord, dict[str, float]]:
    """Multi-DG run: per DG droop -> voltage reference and frequency -> controller; the
    plant gets every DG's command and frequency.

        for k in steps:
            meas = plant.measure()                        # each DG in its own frame
            d_k  = droop.make_step(meas_k.v, meas_k.i_o)  # P, Q -> LPF -> f_k, v*_k
            u_k  = controller.step(meas_k, v*_k, est_k, omega = 2 pi f_k)
            plant.step(u, frequencies=f)

    Droop settings: config/droop.yaml (or ``droop_files``) overridden by the scenario's
    ``dgs.<dg>.droop``. The GP estimator runs only for ``lrmpc`` (the one controller that
    uses it) unless ``run_estimator`` says otherwise: it costs ~0.5 ms per DG and step.
    """
    from droop_node.config import droop_config
    from droop_node.droop import DroopController

    t_start = time.perf_counter()
    sim = make_simulator(scenario, seed=seed)
    if settings is None:
        settings = default_settings(sim.dg_names, controller)
    stacks: dict[str, DGStack] = {
        dg: build_dg_stack(controller, scenario, dg, settings.get(dg, {})) for dg in sim.dg_names
    }
    droops = {
        dg: DroopController(
            droop_config(dg, scenario.dgs[dg].nominal, droop_files, scenario.dgs[dg].droop)
        )
        for dg in sim.dg_names
    }
    use_gp = controller == "lrmpc" if run_estimator is None else bool(run_estimator)
    recorders = {dg: DGRecorder() for dg in sim.dg_names}
    estimates: dict[str, Any] = {dg: None for dg in sim.dg_names}
    startup_s = time.perf_counter() - t_start

    bar = Progress(sim.n_steps, scenario.T_s, enabled=progress)
    t0 = time.perf_counter()
    for k in range(sim.n_steps):
        meas = sim.measure()
        commands, freqs = {}, {}
        for dg in sim.dg_names:
            m, st = meas[dg], stacks[dg]
            d = droops[dg].make_step(m.v_dq, m.i_o_dq)
            est = estimates[dg]
            out = st.controller.step(
                ControllerInput(k, m.t, m.x, m.i_o_dq, d.v_ref, est, omega=d.omega)
            )
            commands[dg] = out.u
            freqs[dg] = d.f_hz
            if use_gp:
                estimates[dg] = st.estimator.step(k, m.i_o_dq)
            row = controller_row(k, m.t, m, d.v_ref, out, est)
            row.update(p=d.p, q=d.q, p_filt=d.p_filtered, q_filt=d.q_filtered, f_hz=d.f_hz)
            recorders[dg].add(**row)
        sim.step(commands, frequencies=freqs)
        bar.update(k + 1)
    wall = time.perf_counter() - t0
    bar.close(sim.n_steps)

    meta = run_meta(scenario, controller, "inprocess", seed)
    meta["droop"] = {dg: droops[dg].config.as_dict() for dg in sim.dg_names}
    meta["network"] = {"dgs": list(sim.dg_names), "buses": list(sim.bus_names)}
    rec = RunRecord(meta=meta, dgs={dg: recorders[dg].freeze() for dg in sim.dg_names})
    attach_plant_log(rec, sim)
    attach_network_log(rec, sim)
    return rec, {"wall_time_s": wall, "startup_s": startup_s}


def attach_network_log(rec: RunRecord, sim) -> None:
    """Multi-DG truth: per DG the true instantaneous P, Q and frame angle; per network bus
    its voltage (dq, magnitude, abc) and PLL frequency (step-rate series under
    ``fine['bus.<b>.*']`` with time ``fine['bus.t']``)."""
    log = sim.log
    for dg in sim.dg_names:
        n = len(rec.dgs[dg]["t"])
        rec.dgs[dg]["p_true"] = np.asarray(log.p[dg])[:n]
        rec.dgs[dg]["q_true"] = np.asarray(log.q[dg])[:n]
        rec.dgs[dg]["delta"] = np.asarray(log.delta[dg])[:n]
    rec.fine["bus.t"] = np.asarray(log.t)
    for b in sim.bus_names:
        rec.fine[f"bus.{b}.v_dq"] = np.asarray(log.bus_v_dq[b])
        rec.fine[f"bus.{b}.v_mag"] = np.asarray(log.bus_voltage[b])
        rec.fine[f"bus.{b}.f_hz"] = np.asarray(log.bus_frequency[b])
        rec.fine[f"bus.{b}.v_abc"] = np.asarray(log.bus_v_abc[b])
