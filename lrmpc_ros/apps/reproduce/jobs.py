"""One closed-loop run of the reproduction: a shipped scenario, possibly varied, and a
controller with its settings.

A :class:`Job` names its run completely, so two sections asking for the same run share
it (:func:`canonical` folds a variation equal to the shipped value into "as shipped").
The variations are the ones the report needs and nothing else: the fundamental rating
S1 of the nonlinear load(s) (the rating sweep), the true filter's deviation
(dR, dL, dC) of every DG (the robustness sweep), parameters of the lrmpc node over the
shipped config/lrmpc.yaml (the paper preset and the departures), and whether the GP
estimator runs (the held preview).

The GP estimator runs for lrmpc only, the one controller that reads its estimate (as
``lrmpc-launch`` does on network scenarios): on a single-DG scenario the other
controllers' summaries are the same with it on or off but for the wall-clock fields, and
it is most of their run time (rmpc on single-dg-harmonic: 1.2 s of CPU with it, 0.3 s
without).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import yaml

from lrmpc_ros.apps.orchestrator.settings import default_settings
from lrmpc_ros.common.config_paths import scenario_path
from plant_sim_node.scenario import Scenario, load_scenario, parse_scenario

UNCERTAINTY_KEYS = ("dR_rel", "dL_rel", "dC_rel")
#: the controller that reads the GP estimate (control/tube_controller.py)
ESTIMATOR_CONTROLLER = "lrmpc"


@dataclass(frozen=True)
class Job:
    """A run: ``scenario`` (a name in config/scenarios) with ``controller``.

    s1_kva: fundamental rating [kVA] of every harmonic load (None: as shipped).
    uncertainty: (dR_rel, dL_rel, dC_rel) of the true filter of every DG (None: as shipped).
    overrides: lrmpc node parameters ((key, value), sorted) over the shipped params files.
    estimator: whether the GP estimator runs (None: for :data:`ESTIMATOR_CONTROLLER` only).
    series: keep the run's per-step arrays for the figures (not part of its identity).
    """

    scenario: str
    controller: str
    s1_kva: float | None = None
    uncertainty: tuple[float, float, float] | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    estimator: bool | None = None
    series: bool = field(default=False, compare=False)

    def __post_init__(self) -> None:
        if self.s1_kva is not None and not (math.isfinite(self.s1_kva) and self.s1_kva > 0):
            raise ValueError(f"s1_kva must be a finite rating > 0, got {self.s1_kva!r}")
        if self.uncertainty is not None and len(self.uncertainty) != 3:
            raise ValueError(
                f"uncertainty must be (dR_rel, dL_rel, dC_rel), got {self.uncertainty}"
            )
        object.__setattr__(self, "overrides", tuple(sorted(self.overrides)))

    @property
    def label(self) -> str:
        """The run's name in results.json and the progress bar."""
        parts = [f"{self.scenario}/{self.controller}"]
        if self.s1_kva is not None:
            parts.append(f"S1={self.s1_kva:g}kVA")
        if self.uncertainty is not None:
            parts.append(
                ",".join(
                    f"{k[:2]}={v:+.3f}"
                    for k, v in zip(UNCERTAINTY_KEYS, self.uncertainty, strict=True)
                )
            )
        parts += [f"{k}={v}" for k, v in self.overrides]
        if self.estimator is not None:
            parts.append(f"estimator={'on' if self.estimator else 'off'}")
        return " ".join(parts)

    @property
    def runs_estimator(self) -> bool:
        """Whether the run steps the GP estimator."""
        return self.controller == ESTIMATOR_CONTROLLER if self.estimator is None else self.estimator


@functools.cache
def shipped_scenario(name: str) -> Scenario:
    """The shipped scenario file ``name`` (parsed once per process)."""
    return load_scenario(name)


def canonical(job: Job) -> Job:
    """``job`` with every variation equal to the shipped value dropped (the same run)."""
    sc = shipped_scenario(job.scenario)
    s1 = job.s1_kva
    ratings = {ld.S1 / 1e3 for ld in sc.loads if ld.type == "harmonic"}
    if s1 is not None and ratings == {s1}:
        s1 = None
    unc = job.uncertainty
    shipped_unc = {
        tuple(getattr(d.uncertainty, k) for k in UNCERTAINTY_KEYS) for d in sc.dgs.values()
    }
    if unc is not None and shipped_unc == {tuple(float(v) for v in unc)}:
        unc = None
    est = job.estimator
    if est is not None and est == (job.controller == ESTIMATOR_CONTROLLER):
        est = None
    return replace(job, s1_kva=s1, uncertainty=unc, estimator=est)


def build_scenario(job: Job) -> Scenario:
    """The Scenario of ``job``: the shipped file, with its variations applied."""
    if job.s1_kva is None and job.uncertainty is None:
        return shipped_scenario(job.scenario)
    path = scenario_path(job.scenario)
    with open(path, encoding="utf-8") as f:
        raw = yaml.safe_load(f)
    if job.s1_kva is not None:
        harmonic = [ld for ld in raw.get("loads", []) if ld.get("type") == "harmonic"]
        if not harmonic:
            raise ValueError(f"s1_kva: scenario {job.scenario!r} has no harmonic load")
        for ld in harmonic:
            ld["S1"] = float(job.s1_kva) * 1e3
    if job.uncertainty is not None:
        for dg in raw["dgs"].values():
            dg["uncertainty"] = dict(
                zip(UNCERTAINTY_KEYS, map(float, job.uncertainty), strict=True)
            )
    return parse_scenario(raw, source=f"{path} ({job.label})")


def job_settings(job: Job, scenario: Scenario) -> dict[str, dict[str, dict[str, Any]]]:
    """Per DG the node settings of ``job``: the shipped params files plus its overrides."""
    settings = default_settings(scenario.dg_names, job.controller)
    overrides: Mapping[str, Any] = dict(job.overrides)
    for dg in settings.values():
        dg["lrmpc"].update(overrides)
    return settings
