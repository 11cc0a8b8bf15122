"""The plant's truth copied into a RunRecord, from the simulator or a stand-in for it.

``sim`` is the in-process simulator, or in ROS mode rebuild.RemotePlant with the truth that
came over the plant_truth and bus_truth topics: one copy for both modes, so their records
hold the same arrays.
"""

from __future__ import annotations

import numpy as np

from lrmpc_ros.apps.results.record import RunRecord


def attach_plant_log(rec: RunRecord, sim) -> None:
    """Per DG the noise-free state and the constraint violations over the recorded steps,
    the abc waveforms on the fine grid, and the events."""
    log = sim.log
    for dg in sim.dg_names:
        n = len(rec.dgs[dg]["t"])
        rec.dgs[dg]["x_true"] = np.asarray(log.x[dg])[:n]
        rec.dgs[dg]["violation"] = np.asarray(log.violation[dg])[:n]
        rec.fine[f"{dg}.v_abc"] = np.asarray(log.v_abc[dg])
        rec.fine[f"{dg}.i_o_abc"] = np.asarray(log.i_o_abc[dg])
    rec.fine["t"] = np.asarray(log.t_fine)
    rec.events = [(float(t), str(s)) for t, s in log.events]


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
