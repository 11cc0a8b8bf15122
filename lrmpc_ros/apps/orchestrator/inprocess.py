"""The in-process run: plant, droop, GP estimators and controllers as plain objects in one loop.

The loop is the distributed system's data flow, written out (do-mpc style):

    for k in steps:
        meas = plant.measure()                          # /dgX/measurement at step k
        r_k  = reference.make_step(meas_k)              # constant, or droop: P, Q -> f_k, v*_k
        u_k  = controller.make_step(meas_k, r_k, est_k) # est_k was computed during step k-1
        est_{k+1} = estimator.make_step(k, meas_k.i_o)  # the GP node's work, off the critical path
        plant.make_step(u, frequencies=f)               # lockstep: once every DG answered

The reference stage is the scenario's constant reference at omega_0, or in a scenario with
a ``network`` section (DGs sharing loads) each DG's droop, whose frequency the plant
applies to that DG's frame. The ROS nodes run the very same cores in the very same order
of data, which is why the two modes give identical trajectories.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from droop_node.droop import DroopController
from lrmpc_ros.apps.orchestrator.planning import uses_estimator
from lrmpc_ros.apps.orchestrator.plant_truth import attach_network_log, attach_plant_log
from lrmpc_ros.apps.orchestrator.progress import Progress
from lrmpc_ros.apps.orchestrator.settings import (
    DGStack,
    build_dg_stack,
    default_settings,
    droop_configs,
)
from lrmpc_ros.apps.results.record import DGRecorder, RunRecord, run_meta
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.record_row import controller_row
from plant_sim_node.scenario import Scenario
from plant_sim_node.simulator import make_simulator


@dataclass(frozen=True)
class DGReference:
    """What one DG's controller tracks at step k."""

    r: np.ndarray  # [v_d*, v_q*] [V]
    omega: float | None = None  # frame speed 2 pi f_k [rad/s]; None: omega_0
    f_hz: float | None = None  # the DG's frequency over [t_k, t_k+1) for the plant; None: f_0
    recorded: dict[str, float] = field(default_factory=dict)  # extra channels of the row


class ScenarioReference:
    """A DG without droop: the scenario's constant reference, at omega_0."""

    def __init__(self, stack: DGStack):
        self.reference = stack.reference

    def make_step(self, m) -> DGReference:
        return DGReference(self.reference(m.t))


class DroopReference:
    """A DG of a network scenario: its droop turns the measured P, Q into v*_k and f_k."""

    def __init__(self, droop: DroopController):
        self.droop = droop

    def make_step(self, m) -> DGReference:
        d = self.droop.make_step(m.v_dq, m.i_o_dq)
        return DGReference(
            d.v_ref,
            d.omega,
            d.f_hz,
            {"p": d.p, "q": d.q, "p_filt": d.p_filtered, "q_filt": d.q_filtered, "f_hz": d.f_hz},
        )


def _loop(sim, stacks, references, progress: bool):
    """The control loop over the whole scenario: (recorders per DG, wall time [s])."""
    dgs = sim.dg_names
    recorders = {dg: DGRecorder() for dg in dgs}
    estimates: dict[str, Any] = dict.fromkeys(dgs)
    bar = Progress(sim.n_steps, sim.scenario.T_s, enabled=progress)
    t0 = time.perf_counter()
    for k in range(sim.n_steps):
        meas = sim.measure()
        commands, freqs = {}, {}
        for dg in dgs:
            m, st = meas[dg], stacks[dg]
            ref = references[dg].make_step(m)
            est = estimates[dg]
            out = st.controller.command(
                ControllerInput(k, m.t, m.x, m.i_o_dq, ref.r, est, omega=ref.omega)
            )
            commands[dg] = out.u
            st.controller.finish_step()  # as a node does once the command is sent
            if ref.f_hz is not None:
                freqs[dg] = ref.f_hz
            if st.estimator is not None:
                estimates[dg] = st.estimator.make_step(k, m.i_o_dq)
            row = controller_row(k, m.t, m, ref.r, out, est)
            row.update(ref.recorded)
            recorders[dg].add(**row)
        sim.make_step(commands, frequencies=freqs or None)
        bar.update(k + 1)
    wall = time.perf_counter() - t0
    bar.close(sim.n_steps)
    return recorders, wall


def run_inprocess(
    scenario: Scenario,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]] | None = None,
    progress: bool = True,
    droop_files=None,
    run_estimator: bool | None = None,
) -> tuple[RunRecord, dict[str, float]]:
    """Run ``scenario`` to its end; ``settings[dg]`` are that DG's node parameters
    (None: the shipped config/ params files).

    Network scenarios: droop settings from config/droop.yaml (or ``droop_files``)
    overridden by the scenario's ``dgs.<dg>.droop``; the GP estimator runs only for
    ``lrmpc`` (the one controller that uses it) unless ``run_estimator`` says otherwise:
    it costs ~0.5 ms per DG and step.
    """
    t_start = time.perf_counter()
    sim = make_simulator(scenario, seed=seed)
    dgs = sim.dg_names
    if settings is None:
        settings = default_settings(dgs, controller)
    use_gp = uses_estimator(scenario, controller) if run_estimator is None else bool(run_estimator)
    stacks = {
        dg: build_dg_stack(controller, scenario, dg, settings.get(dg, {}), with_estimator=use_gp)
        for dg in dgs
    }
    try:
        droops = {dg: DroopController(c) for dg, c in droop_configs(scenario, droop_files).items()}
        references = {
            dg: DroopReference(droops[dg]) if droops else ScenarioReference(stacks[dg])
            for dg in dgs
        }
        startup_s = time.perf_counter() - t_start
        recorders, wall = _loop(sim, stacks, references, progress)
    finally:  # the GP's refit worker processes: never left behind, also on Ctrl-C
        for st in stacks.values():
            if st.estimator is not None:
                st.estimator.close()

    meta = run_meta(scenario, controller, "inprocess", seed)
    if droops:
        meta["droop"] = {dg: droops[dg].config.as_dict() for dg in dgs}
        meta["network"] = {"dgs": list(dgs), "buses": list(sim.bus_names)}
    rec = RunRecord(meta=meta, dgs={dg: recorders[dg].freeze() for dg in dgs})
    attach_plant_log(rec, sim)
    if droops:
        attach_network_log(rec, sim)
    return rec, {"wall_time_s": wall, "startup_s": startup_s}
