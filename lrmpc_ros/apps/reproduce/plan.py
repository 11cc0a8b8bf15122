"""The job list of ``lrmpc-reproduce``: every section's runs, each run once, longest first.

Sections (:mod:`paper_tables`, :mod:`droop`, :mod:`robustness`, :mod:`rating`,
:mod:`departures`, :mod:`commissioned`, :mod:`previewed`) each say which runs they need;
a run two sections need (the shipped single-dg-harmonic runs are a table row, a
robustness grid point, a rating point and the departures' reference) is run once
(:func:`~lrmpc_ros.apps.reproduce.runs.unique_jobs`). :mod:`commissioned` also has a
second phase (:func:`second_phase`): runs that need the first phase's results.
Network scenarios (several DGs, 1.2 s simulated) go first so that the pool's last
minutes are not spent waiting on one long run.
"""

from __future__ import annotations

from lrmpc_ros.apps.orchestrator.planning import is_network
from lrmpc_ros.apps.reproduce import (
    commissioned,
    departures,
    droop,
    paper_tables,
    previewed,
    rating,
    robustness,
)
from lrmpc_ros.apps.reproduce.jobs import Job, shipped_scenario
from lrmpc_ros.apps.reproduce.runs import Runs, unique_jobs


def expected_cost(job: Job) -> float:
    """Simulated DG-steps of ``job``: the order of its run time."""
    sc = shipped_scenario(job.scenario)
    return sc.n_steps * len(sc.dg_names) * (2.0 if is_network(sc) else 1.0)


def plan(quick: bool) -> list[Job]:
    """Every run of the report (``quick``: the short list the tests use)."""
    wanted = (
        paper_tables.jobs(quick)
        + droop.jobs(quick)
        + robustness.jobs(quick)
        + rating.jobs(quick)
        + departures.jobs(quick)
        + commissioned.jobs(quick)
        + previewed.jobs(quick)
    )
    return sorted(unique_jobs(wanted), key=expected_cost, reverse=True)


def second_phase(runs: Runs, quick: bool) -> list[Job]:
    """The runs that need the first phase's results (:mod:`commissioned`'s models at the
    filter estimates), each once."""
    return sorted(
        unique_jobs(commissioned.second_jobs(runs, quick)), key=expected_cost, reverse=True
    )
