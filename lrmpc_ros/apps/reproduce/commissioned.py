"""The tube at a commissioned model (docs/preview.md section 7, ``lrmpc-launch --commission``).

Two phases, since the second runs depend on the first: per scenario, lrmpc on the
nominal model with its filter estimate on (:func:`jobs`, with the other sections' runs);
then lrmpc and rmpc with the model at that run's last estimate (:func:`second_jobs`).
:func:`results` sets lrmpc's mean v_d tightening against rmpc's on the same model, over
the THD window and over the run, with both w_coverage and THD, beside the nominal
model's (the Table II / III and Sec. V-A runs of :mod:`paper_tables`, or "-" where
``--quick`` did not run them).
"""

from __future__ import annotations

from typing import Any

from lrmpc_ros.apps.orchestrator.commissioning import MODEL_KEYS
from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.paper_tables import TABLE_II_CASES
from lrmpc_ros.apps.reproduce.runs import Runs, margin_mean, number, w_coverage

SCENARIOS = ("single-dg-harmonic", "single-dg-cpl", *TABLE_II_CASES, "table3-5-7-11-thd38")
#: --quick: one scenario (three runs and one K search)
QUICK_SCENARIOS = ("single-dg-harmonic",)
ESTIMATE_ON = (("mpc.lrmpc_filter_estimate", True),)


def scenarios(quick: bool) -> tuple[str, ...]:
    return QUICK_SCENARIOS if quick else SCENARIOS


def jobs(quick: bool) -> list[Job]:
    """The first phase: lrmpc on the nominal model, its filter estimate on."""
    return [Job(s, "lrmpc", overrides=ESTIMATE_ON) for s in scenarios(quick)]


def estimate(runs: Runs, scenario: str) -> list[float] | None:
    """The first phase's last filter estimate (dR, dL, dC) of ``scenario``, or None."""
    d = runs.dg(Job(scenario, "lrmpc", overrides=ESTIMATE_ON))
    theta = (d or {}).get("filter_estimate", {}).get("dR_dL_dC")
    values = [number(v) for v in theta or ()]
    return values if len(values) == 3 and None not in values else None


def _at(scenario: str, controller: str, theta) -> Job:
    return Job(scenario, controller, overrides=tuple(zip(MODEL_KEYS, theta, strict=True)))


def second_jobs(runs: Runs, quick: bool) -> list[Job]:
    """The second phase: lrmpc and rmpc at each first-phase estimate."""
    out = []
    for s in scenarios(quick):
        theta = estimate(runs, s)
        if theta is not None:
            out += [_at(s, "lrmpc", theta), _at(s, "rmpc", theta)]
    return out


def tube_against(runs: Runs, lrmpc: Job, rmpc: Job) -> dict[str, Any]:
    """lrmpc's mean v_d tightening against rmpc's (over the THD window and the run), both
    w_coverage and THD, of two finished runs."""
    a, b = runs.dg(lrmpc), runs.dg(rmpc)
    out: dict[str, Any] = {}
    for stat, key in (("mean_thd_window", "ratio_thd_window"), ("mean", "ratio")):
        la, rb = margin_mean(a, "v_d", stat), margin_mean(b, "v_d", stat)
        out[f"lrmpc_v_d_{stat}"], out[f"rmpc_v_d_{stat}"] = la, rb
        out[key] = la / rb if la is not None and rb else None
    out |= {
        "lrmpc_w_coverage": w_coverage(a),
        "rmpc_w_coverage": w_coverage(b),
        "lrmpc_thd_percent": runs.thd(lrmpc),
        "rmpc_thd_percent": runs.thd(rmpc),
        "errors": [e for e in (runs.error(lrmpc), runs.error(rmpc)) if e],
    }
    return out


def results(runs: Runs, quick: bool) -> dict[str, Any]:
    rows = []
    for s in scenarios(quick):
        theta = estimate(runs, s)
        row: dict[str, Any] = {"scenario": s, "estimate_dR_dL_dC": theta}
        row["nominal"] = tube_against(runs, Job(s, "lrmpc"), Job(s, "rmpc"))
        row["commissioned"] = (
            tube_against(runs, _at(s, "lrmpc", theta), _at(s, "rmpc", theta)) if theta else None
        )
        rows.append(row)
    return {"rows": rows}
