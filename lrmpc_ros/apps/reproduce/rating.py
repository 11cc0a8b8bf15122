"""The nonlinear-load-rating sweep of Table II (the paper states no rating).

Each Table II case is run with the fundamental rating S1 of its harmonic load moved over
:data:`RATINGS_KVA` at the case's current THD (the shipped files keep 100 kVA). The
report reads, per case and controller, the rating at which our THD equals the paper's
value: the first crossing of the piecewise-linear curve through the runs (a reading of
the curve, never a setting: no rating is tuned per scenario).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.paper_tables import CONTROLLERS, TABLE_II_CASES
from lrmpc_ros.apps.reproduce.paper_values import paper_thd
from lrmpc_ros.apps.reproduce.runs import Runs

RATINGS_KVA = (10.0, 25.0, 50.0, 100.0, 150.0)
QUICK_RATINGS_KVA = (25.0, 100.0)
QUICK_CASES = TABLE_II_CASES[:1]


def jobs(quick: bool) -> list[Job]:
    ratings = QUICK_RATINGS_KVA if quick else RATINGS_KVA
    cases = QUICK_CASES if quick else TABLE_II_CASES
    return [Job(case, c, s1_kva=s) for case in cases for c in CONTROLLERS for s in ratings]


def crossing(x: Sequence[float], y: Sequence[float | None], target: float) -> float | None:
    """The smallest x at which the piecewise-linear curve through (x, y) reaches
    ``target`` (x increasing); None if it does not within the range or a y is missing."""
    if len(x) != len(y):
        raise ValueError(f"x and y: lengths {len(x)} and {len(y)} differ")
    if any(v is None for v in y) or len(x) < 2:
        return None
    for i in range(len(x) - 1):
        x0, x1, y0, y1 = x[i], x[i + 1], y[i], y[i + 1]
        if (y0 - target) * (y1 - target) <= 0:
            if y1 == y0:
                return float(x0)
            return float(x0 + (target - y0) * (x1 - x0) / (y1 - y0))
    return None


def results(runs: Runs, quick: bool) -> dict[str, Any]:
    """Per case and controller the THD at every rating and the rating that reads the
    paper's value (``paper_rating_kva``; None where the paper's value lies outside the
    curve, with ``paper_below_range`` telling on which side)."""
    ratings = list(QUICK_RATINGS_KVA if quick else RATINGS_KVA)
    cases = []
    for case in QUICK_CASES if quick else TABLE_II_CASES:
        curves = {}
        for c in CONTROLLERS:
            thd = [runs.thd(Job(case, c, s1_kva=s)) for s in ratings]
            paper = paper_thd(case, c)
            reading = crossing(ratings, thd, paper) if paper is not None else None
            curves[c] = {
                "thd_percent": thd,
                "paper_thd_percent": paper,
                "paper_rating_kva": reading,
                "paper_side": _side([v for v in thd if v is not None], paper),
            }
        cases.append({"scenario": case, "controllers": curves})
    return {"ratings_kva": ratings, "cases": cases, "reading_span_kva": _spans(cases)}


def _spans(cases: list[dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per controller the smallest and largest rating reading over the cases: one rating
    reproduces the paper's column only if they agree."""
    out = {}
    for c in CONTROLLERS:
        read = [k["controllers"][c]["paper_rating_kva"] for k in cases]
        read = [v for v in read if v is not None]
        out[c] = {"min": min(read) if read else None, "max": max(read) if read else None}
    return out


def _side(thd: list[float], paper: float | None) -> str | None:
    """Where the paper's value lies against the range of our curve."""
    if paper is None or not thd:
        return None
    if paper < min(thd):
        return "below"
    return "above" if paper > max(thd) else "within"
