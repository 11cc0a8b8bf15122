"""The RunRecord of a ROS-mode run, rebuilt from its RunCollection (live or from a bag).

The rows are the controller nodes' own ``controller_row`` output (the ``ros.*`` node flags
stripped); the plant's truth (true state, abc waveforms, per-bus series, events) comes
from its plant_truth, bus_truth and done messages through :class:`RemotePlant`, which
stands in for the simulator in the very functions that copy the in-process truth
(plant_truth.attach_plant_log, attach_network_log). So a ROS run and an in-process run
of the same seed give equal records, bit for bit, except for wall-clock timings.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lrmpc_ros.apps.orchestrator.collection import RunCollection
from lrmpc_ros.apps.orchestrator.planning import droop_config_of, is_network
from lrmpc_ros.apps.orchestrator.plant_truth import attach_network_log, attach_plant_log
from lrmpc_ros.apps.results.record import DGRecorder, RunRecord, run_meta
from lrmpc_ros.common.status import MISSED, STATUS_CODES

#: plant_truth fields that are boolean in the simulator's log (sent as 0.0 / 1.0)
BOOL_FIELDS = ("saturated", "violation")
#: plant_truth fields that are not a per-step series of the log (or are fine-grid data)
NOT_PER_STEP = ("step", "t", "missed", "t_fine")
FINE_FIELDS = ("v_abc", "i_o_abc")
NODE_FLAG_PREFIX = "ros."


class RemoteLog:
    """The parts of SimulationLog a RunRecord needs, assembled from plant_truth messages."""

    def __init__(
        self,
        dgs,
        per_step: dict[str, dict[str, np.ndarray]],
        t_fine: np.ndarray,
        fine: dict[str, dict[str, np.ndarray]],
        events: list[tuple[float, str]],
    ):
        self.dg_names = tuple(dgs)
        self._per_step = per_step  # name -> dg -> (K, ...)
        self.t_fine = t_fine
        self._fine = fine  # name -> dg -> (3, n)
        self.events = events

    def __getattr__(self, name: str):
        d = self.__dict__
        if name in d.get("_per_step", {}):
            return d["_per_step"][name]
        if name in d.get("_fine", {}):
            return d["_fine"][name]
        if name == "x_true" and "x" in d.get("_per_step", {}):
            return d["_per_step"]["x"]
        raise AttributeError(name)


class RemotePlant:
    """Stands in for the simulator in attach_plant_log (``dg_names``, ``log``) and, for a
    network run, attach_network_log (``bus_names``; the log's per-bus series)."""

    def __init__(self, log: RemoteLog, bus_names=()):
        self.log = log
        self.dg_names = log.dg_names
        self.bus_names = tuple(bus_names)


def build_record(
    collection: RunCollection, scenario, controller: str, seed: int
) -> tuple[RunRecord, dict[str, Any]]:
    """(RunRecord, info) of the steps covered from 0 on by every DG's truth; ``info``:
    ``steps_recorded`` and per DG ``rows_missing`` (steps without a status row, filled
    with 'missed' placeholders)."""
    dgs = collection.dgs
    truth, n = contiguous_truth(collection)
    recorders, missing_rows = {}, {}
    per_step: dict[str, dict[str, np.ndarray]] = {}
    fine: dict[str, dict[str, np.ndarray]] = {}
    t_fine = np.zeros(0)
    for dg in dgs:
        rows = truth[dg][:n]
        recorders[dg], missing_rows[dg] = dg_recorder(collection.status_rows(dg), rows)
        add_truth_series(per_step, fine, dg, rows)
        if rows:
            t_fine = np.concatenate([r["t_fine"] for r in rows])
    events = done_events(collection.done_values())
    meta = run_meta(scenario, controller, "ros", seed)
    log = RemoteLog(dgs, per_step, t_fine, fine, events)
    bus_names: list[str] = []
    if is_network(scenario):
        meta["droop"] = {dg: droop_config_of(scenario, dg).as_dict() for dg in dgs}
        bus_names = attach_bus_truth(log, collection.bus_rows()[:n])
        meta["network"] = {"dgs": list(dgs), "buses": bus_names}
    rec = RunRecord(meta=meta, dgs={dg: recorders[dg].freeze() for dg in dgs})
    if n:
        plant = RemotePlant(log, bus_names)
        attach_plant_log(rec, plant)
        if is_network(scenario):
            attach_network_log(rec, plant)
    else:
        rec.events = events
    return rec, {"rows_missing": missing_rows, "steps_recorded": n}


def contiguous_truth(collection: RunCollection) -> tuple[dict[str, list[dict]], int]:
    """Per DG its truth rows from step 0 on without a gap, and the steps every DG covers."""
    n = collection.n_steps
    out = {}
    for dg in collection.dgs:
        rows = collection.truth_rows(dg)
        m = 0
        while m < len(rows) and int(rows[m]["step"]) == m:
            m += 1
        out[dg] = rows[:m]
        n = min(n, m)
    return out, n


def dg_recorder(status_rows: list[dict], truth: list[dict]) -> tuple[DGRecorder, int]:
    """One DG's rows over the steps of ``truth``: its status row where one arrived, else
    a 'missed' placeholder; the node flags stripped, ``missed`` from the plant's truth.
    Returns the recorder and the number of placeholders."""
    by_step = {int(r["k"]): r for r in status_rows}
    rec = DGRecorder()
    template = None
    missing = 0
    for k, plant_row in enumerate(truth):
        row = by_step.get(k)
        if row is None:
            missing += 1
            row = missed_row(template, k, plant_row)
        elif template is None:  # the first row that arrived (stripped below) shapes the rest
            template = row
        for key in [key for key in row if key.startswith(NODE_FLAG_PREFIX)]:
            del row[key]
        row["missed"] = float(plant_row["missed"])
        rec.add(**row)
    return rec, missing


def missed_row(template: dict | None, k: int, truth: dict) -> dict:
    """A row for a step whose controller status never arrived (status 'missed'): NaN in
    every field of the DG's other rows, the plant's applied input as ``u``."""
    code = float(STATUS_CODES[MISSED])
    if template is None:
        return {"k": float(k), "t": float(truth["t"]), "status": code}
    row = {}
    for key, v in template.items():
        row[key] = np.full_like(v, math.nan) if isinstance(v, np.ndarray) else math.nan
    row.update(k=float(k), t=float(truth["t"]), status=code)
    if "u" in row and "u_applied" in truth:
        row["u"] = np.array(truth["u_applied"], dtype=float)
    return row


def add_truth_series(per_step: dict, fine: dict, dg: str, truth: list[dict]) -> None:
    """``dg``'s truth rows as the simulator's log holds them: per-step series (``x``,
    ``violation``, ...) and the fine-grid waveforms joined along time."""
    if not truth:
        return
    for key in truth[0]:
        if key in NOT_PER_STEP or key.endswith("_abc"):
            continue
        a = np.array([r[key] for r in truth])
        per_step.setdefault(key, {})[dg] = a.astype(bool) if key in BOOL_FIELDS else a
    for key in FINE_FIELDS:
        if key in truth[0]:
            fine.setdefault(key, {})[dg] = np.concatenate([r[key] for r in truth], axis=1)


def done_events(done: dict[str, str]) -> list[tuple[float, str]]:
    """The plant's events from /plant/done (``event.<i>.t``, ``event.<i>.text``)."""
    events = []
    j = 0
    while f"event.{j}.t" in done:
        events.append((float(done[f"event.{j}.t"]), done[f"event.{j}.text"]))
        j += 1
    return events


def attach_bus_truth(log: RemoteLog, rows: list[dict]) -> list[str]:
    """Per-bus series of the bus truth ``rows`` onto ``log`` (the attributes
    attach_network_log reads); returns the bus names in the plant's order."""
    names = [key[: -len(".v_dq")] for key in (rows[0] if rows else {}) if key.endswith(".v_dq")]
    log.t = np.array([r["t"] for r in rows], dtype=float)
    log.bus_v_dq = {b: np.array([r[f"{b}.v_dq"] for r in rows]).reshape(-1, 2) for b in names}
    log.bus_voltage = {b: np.hypot(v[:, 0], v[:, 1]) for b, v in log.bus_v_dq.items()}
    log.bus_frequency = {b: np.array([r[f"{b}.f_hz"] for r in rows], dtype=float) for b in names}
    log.bus_v_abc = {
        b: (np.concatenate([r[f"{b}.v_abc"] for r in rows], axis=1) if rows else np.zeros((3, 0)))
        for b in names
    }
    return names


def node_flags(collection: RunCollection) -> dict[str, dict[str, Any]]:
    """The ``ros.*`` channels of every controller status row, summarised per DG: counts
    (sums), timings (``*_us``: median, p99, mean)."""
    out = {}
    for dg in collection.dgs:
        cols: dict[str, list[np.ndarray]] = {}
        for row in collection.status_rows(dg):
            for key, v in row.items():
                if key.startswith(NODE_FLAG_PREFIX):
                    cols.setdefault(key[len(NODE_FLAG_PREFIX) :], []).append(np.atleast_1d(v))
        out[dg] = {k: _flag_summary(k, np.concatenate(v)) for k, v in cols.items()}
    return out


def _flag_summary(key: str, v: np.ndarray):
    a = v[np.isfinite(v)]
    if not key.endswith("_us"):
        return int(np.sum(a))
    if not a.size:
        return None
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "mean": float(np.mean(a)),
    }
