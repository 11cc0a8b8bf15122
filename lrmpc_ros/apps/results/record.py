"""RunRecord: everything one run produced, in one format for every mode.

The in-process runner, the ROS orchestrator (from topics) and ``lrmpc-report`` (from a
rosbag2) all fill a RunRecord; summary.json, report.md and the figures are computed from
it by one code path, so the three agree by construction.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


class DGRecorder:
    """Accumulates one DG's per-step rows; ``freeze()`` turns them into arrays."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {}
        self.margin_names: list[str] = []

    def add(self, **row: Any) -> None:
        for k, v in row.items():
            self.rows.setdefault(k, []).append(v)

    def freeze(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.rows.items():
            out[k] = np.asarray(v, dtype=float)
        return out


@dataclass
class RunRecord:
    meta: dict[str, Any]
    dgs: dict[str, dict[str, np.ndarray]]  # per DG: name -> array over steps
    fine: dict[str, np.ndarray] = field(default_factory=dict)  # 't', '<dg>.v_abc', ...
    events: list[tuple[float, str]] = field(default_factory=list)

    def save(self, path: str | Path) -> None:
        arrays = {f"dg/{dg}/{k}": v for dg, d in self.dgs.items() for k, v in d.items()}
        arrays.update({f"fine/{k}": v for k, v in self.fine.items()})
        meta = dict(self.meta, events=self.events)
        np.savez_compressed(path, __meta__=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> RunRecord:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            dgs: dict[str, dict[str, np.ndarray]] = {}
            fine: dict[str, np.ndarray] = {}
            for key in z.files:
                if key.startswith("dg/"):
                    _, dg, name = key.split("/", 2)
                    dgs.setdefault(dg, {})[name] = z[key]
                elif key.startswith("fine/"):
                    fine[key[5:]] = z[key]
        events = [tuple(e) for e in meta.pop("events", [])]
        return cls(meta=meta, dgs=dgs, fine=fine, events=events)


def scenario_metrics(scenario) -> dict[str, Any]:
    """What the summary needs of the scenario: T_s, f_0 and the THD settings."""
    return {
        "T_s": float(scenario.T_s),
        "f0": float(scenario.f_0),
        "thd_window_s": [float(v) for v in scenario.thd_window],
        "thd_max_order": int(scenario.thd_max_order),
        "fine_dt": float(scenario.h_fine),
    }


def run_meta(scenario, controller: str, mode: str, seed: int) -> dict[str, Any]:
    """RunRecord.meta of a run of ``scenario`` (network runs add ``droop`` and ``network``)."""
    return {
        "scenario": scenario.name,
        "controller": controller,
        "mode": mode,
        "seed": int(seed),
        **scenario_metrics(scenario),
    }
