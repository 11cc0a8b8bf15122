"""What each departure from the paper does, and the paper's literal formulation as a row.

A departure is one setting where the project differs from the paper's text
(/work/shared/paper/README.md lists why): its row runs single-dg-harmonic with the
paper's choice and compares with the same controller on its reference settings (the
shipped config unless ``base`` says otherwise), both full runs.

The ``paper`` preset is every literal choice that has an option at once: the cost on
||u~||_R (``mpc.cost: paper``), Algorithm 1 step 4 (x~_0 = x_t, ``mpc.initial_constraint:
measured``), no reference integrator (the paper has none), constant references
(``mpc.stage_reference: steady``) and no learned ripple input (``mpc.harmonic_compensation:
none``). The paper's nominal model
without the load current has no option yet: it is listed as needed, not run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lrmpc_ros.apps.reproduce.diagnosis import failure_mode
from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.runs import Runs

SCENARIO = "single-dg-harmonic"
PAPER_COST = ("mpc.cost", "paper")
MEASURED_INITIAL_STATE = ("mpc.initial_constraint", "measured")
NO_INTEGRATOR = ("mpc.reference_integral_gain", 0.0)
STEADY_REFERENCE = ("mpc.stage_reference", "steady")
NO_HARMONIC_COMPENSATION = ("mpc.harmonic_compensation", "none")
#: the paper's literal formulation, as lrmpc node parameters
PAPER_PRESET = (
    PAPER_COST,
    MEASURED_INITIAL_STATE,
    NO_INTEGRATOR,
    STEADY_REFERENCE,
    NO_HARMONIC_COMPENSATION,
)
PRESET_CONTROLLERS = ("lrmpc", "rmpc", "mpc")
#: literal choices of the paper that no option reproduces yet
OPTIONS_NEEDED = (
    "the nominal model without the load current (the paper's eq. (ModelDisc) feeds no i_o "
    "forward): no controller option selects it",
)


@dataclass(frozen=True)
class Departure:
    name: str
    ours: str
    paper: str
    overrides: tuple[tuple[str, Any], ...] = ()
    estimator: bool | None = None
    controllers: tuple[str, ...] = PRESET_CONTROLLERS
    base: tuple[tuple[str, Any], ...] = ()  # the reference run's overrides

    def reference_job(self, controller: str) -> Job:
        return Job(SCENARIO, controller, overrides=self.base)

    def paper_job(self, controller: str) -> Job:
        return Job(
            SCENARIO,
            controller,
            overrides=self.base + self.overrides,
            estimator=self.estimator,
        )


DEPARTURES = (
    Departure(
        "cost",
        "||u~ - u_r||_R (offset-free, README item 2)",
        "||u~||_R (mpc.cost: paper)",
        (PAPER_COST,),
    ),
    Departure(
        "cost, without the reference integrator",
        "||u~ - u_r||_R",
        "||u~||_R; both with mpc.reference_integral_gain: 0",
        (PAPER_COST,),
        base=(NO_INTEGRATOR,),
    ),
    Departure(
        "reference integrator",
        "slow integral correction of r (gain 0.03 per step)",
        "none (mpc.reference_integral_gain: 0)",
        (NO_INTEGRATOR,),
    ),
    Departure(
        "initial state x~_0",
        "free, x_t - x~_0 in the tube cross-section (Mayne et al.)",
        "x~_0 = x_t, Algorithm 1 step 4 (mpc.initial_constraint: measured)",
        (MEASURED_INITIAL_STATE,),
        controllers=("lrmpc", "rmpc"),
    ),
    Departure(
        "stage reference",
        "the nominal trajectory closest to the steady states under the preview",
        "the steady state of each stage (mpc.stage_reference: steady)",
        (STEADY_REFERENCE,),
        controllers=("lrmpc",),
    ),
    Departure(
        "harmonic compensation",
        "a learned input at +-6 f and +-12 f in dq cancels the load's ripple (docs/harmonics.md)",
        "none (mpc.harmonic_compensation: none)",
        (NO_HARMONIC_COMPENSATION,),
        controllers=("lrmpc",),
    ),
    Departure(
        "preview",
        "GP-predicted load current over the horizon",
        "held measurement (GP estimator off: W_1 falls back to the worst case)",
        estimator=False,
        controllers=("lrmpc",),
    ),
)


#: --quick: the departures run (their lrmpc row), besides the paper preset's lrmpc row
QUICK_DEPARTURES = ("preview", "harmonic compensation")


def _rows(quick: bool) -> list[tuple[Departure, str]]:
    """(departure, controller) of every departure row run."""
    return [
        (dep, c)
        for dep in DEPARTURES
        if not quick or dep.name in QUICK_DEPARTURES
        for c in dep.controllers
        if not quick or c == "lrmpc"
    ]


def _preset_controllers(quick: bool) -> tuple[str, ...]:
    return ("lrmpc",) if quick else PRESET_CONTROLLERS


def jobs(quick: bool) -> list[Job]:
    out = []
    for dep, c in _rows(quick):
        out += [dep.reference_job(c), dep.paper_job(c)]
    for c in _preset_controllers(quick):
        out += [Job(SCENARIO, c), Job(SCENARIO, c, overrides=PAPER_PRESET)]
    return out


def _pair(runs: Runs, reference: Job, varied: Job) -> dict[str, Any]:
    """Both runs of a row (labels None where not run: --quick)."""
    ours, theirs = runs.thd(reference), runs.thd(varied)
    d = runs.dg(varied)
    return {
        "reference_run": reference.label if reference in runs else None,
        "paper_run": varied.label if varied in runs else None,
        "thd_percent": ours,
        "paper_choice_thd_percent": theirs,
        "difference": theirs - ours if ours is not None and theirs is not None else None,
        "fallbacks": d["fallbacks"] if d else None,
        "v_d_mean_error": d["v_d_mean_error"] if d else None,
        "failure_mode": failure_mode(d, runs.ripple(varied)) if d else runs.error(varied),
        "error": runs.error(varied) or runs.error(reference),
    }


def results(runs: Runs) -> dict[str, Any]:
    departures = [
        {"name": dep.name, "ours": dep.ours, "paper": dep.paper, "controller": c}
        | _pair(runs, dep.reference_job(c), dep.paper_job(c))
        for dep in DEPARTURES
        for c in dep.controllers
    ]
    preset = [
        {"controller": c} | _pair(runs, Job(SCENARIO, c), Job(SCENARIO, c, overrides=PAPER_PRESET))
        for c in PRESET_CONTROLLERS
    ]
    return {
        "scenario": SCENARIO,
        "paper_preset": {"settings": dict(PAPER_PRESET), "rows": preset},
        "departures": departures,
        "options_needed": list(OPTIONS_NEEDED),
    }
