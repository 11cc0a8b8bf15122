"""The finished runs, looked up by the job that asked for them.

Sections ask for runs by :class:`~lrmpc_ros.apps.reproduce.jobs.Job`; a job and its
:func:`~lrmpc_ros.apps.reproduce.jobs.canonical` form are the same run, so a section never
needs to know that another one asked for it too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import replace
from typing import Any

from lrmpc_ros.apps.reproduce.jobs import Job, canonical


def unique_jobs(jobs: Iterable[Job]) -> list[Job]:
    """``jobs`` in canonical form, each run once (first place kept; it keeps its series
    if any of its duplicates asked for them)."""
    order: dict[Job, Job] = {}
    for job in jobs:
        c = canonical(job)
        if c in order:
            if c.series and not order[c].series:
                order[c] = replace(order[c], series=True)
        else:
            order[c] = c
    return list(order.values())


def number(v: Any) -> float | None:
    """A JSON number: None for a missing or non-finite value."""
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


class Runs:
    """The results of :func:`~lrmpc_ros.apps.reproduce.workers.run_jobs`, by job."""

    def __init__(self, results: Mapping[Job, dict]):
        self._results = {canonical(j): r for j, r in results.items()}

    def __contains__(self, job: Job) -> bool:
        return canonical(job) in self._results

    def result(self, job: Job) -> dict | None:
        """The worker's result of ``job``; None if it was not run (``--quick``)."""
        return self._results.get(canonical(job))

    def dg(self, job: Job, dg: str = "dg1") -> dict[str, Any] | None:
        """summary.json's ``dgs[dg]`` of ``job``; None if not run or failed."""
        r = self.result(job)
        return r["summary"]["dgs"].get(dg) if r and r["summary"] else None

    def summary(self, job: Job) -> dict[str, Any] | None:
        r = self.result(job)
        return r["summary"] if r else None

    def thd(self, job: Job, dg: str = "dg1") -> float | None:
        d = self.dg(job, dg)
        return number(d["thd_percent"]) if d else None

    def passive_thd(self, job: Job, dg: str = "dg1") -> float | None:
        """THD [%] of the bare LC filter with this run's load current (diagnosis.passive_thd)."""
        r = self.result(job)
        return number(r.get("passive_thd", {}).get(dg)) if r else None

    def ripple(self, job: Job, dg: str = "dg1") -> dict[str, Any]:
        r = self.result(job)
        return r.get("ripple", {}).get(dg, {}) if r else {}

    def series(self, job: Job) -> dict[str, Any] | None:
        r = self.result(job)
        return r.get("series") if r else None

    def error(self, job: Job) -> str | None:
        r = self.result(job)
        return r.get("error") if r else None

    def items(self):
        return self._results.items()


def w_coverage(dg_summary: Mapping[str, Any] | None) -> float | None:
    """The fraction of steps whose realised disturbance lay in the set used, where the
    summary has it (issue 14 adds it; None before)."""
    if not dg_summary:
        return None
    v = dg_summary.get("w_coverage", dg_summary.get("tube", {}).get("w_coverage"))
    return number(v)


def margin_mean(
    dg_summary: Mapping[str, Any] | None, row: str = "v_d", stat: str = "mean"
) -> float | None:
    """The mean tightening of constraint ``row`` [V or A] over the run (``stat`` "mean")
    or over the THD window ("mean_thd_window"); None without a tube."""
    if not dg_summary:
        return None
    stats = dg_summary.get("tube", {}).get(row)
    return number(stats.get(stat)) if isinstance(stats, Mapping) else None
