"""The robustness sweep: every controller on plants off the nominal filter by (dR, dL, dC),
inside and beyond the paper's design box |dR| <= 0.1 R_f, |dL| <= 0.2 L_f, |dC| <= 0.1 C_f.

The true filter of the scenario's DG is moved; the controllers keep the nominal model
and their design for the box. A grid point is given in multiples of the box per axis
(1: on its face, 1.5: half as far again beyond it; :data:`FULL_POINTS`). Per controller
and point the row holds THD, constraint violations, fallbacks, the run's status and
``w_coverage`` where the summary has them (issue 14 classifies "unstable" / "degraded" in
the status).

:func:`robustness_sweep` is the sweep as one call (its own worker pool), for
benchmarks/robustness_sweep.py and the like; ``lrmpc-reproduce`` runs the same
:func:`sweep_jobs` in its shared job list.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.runs import Runs, number, w_coverage
from lrmpc_ros.apps.reproduce.workers import run_jobs

#: the paper's design box (dR_rel, dL_rel, dC_rel), Sec. V
BOX = (0.1, 0.2, 0.1)
SCENARIO = "single-dg-harmonic"
CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")


def box_grid(levels: Sequence[Sequence[float]]) -> list[tuple[float, float, float]]:
    """Every combination of the per-axis ``levels`` (dR, dL, dC; multiples of :data:`BOX`)."""
    if len(levels) != 3 or not all(levels):
        raise ValueError(f"levels: need three non-empty level lists (dR, dL, dC), got {levels!r}")
    return [tuple(float(s) for s in combo) for combo in itertools.product(*levels)]


_WIDE = (-1.5, -1.0, 0.0, 1.0, 1.5)
#: the full sweep: the (dL, dC) plane at dR = +0.1 R_f from 1.5 box widths below to 1.5
#: above (R_f, 1.5 mOhm, moves the loop least), and the box vertices at dR = -0.1 R_f, so
#: that all 8 vertices are run
FULL_POINTS = box_grid(((1.0,), _WIDE, _WIDE)) + box_grid(((-1.0,), (-1.0, 1.0), (-1.0, 1.0)))
#: --quick: two stable vertices (one is the shipped scenario); an unstable point costs
#: up to twenty times a stable one (fallbacks, cold QP starts)
QUICK_POINTS = box_grid(((1.0,), (1.0,), (-1.0, 1.0)))


def axis_levels(points: Sequence[Sequence[float]]) -> list[list[float]]:
    """Per axis (dR, dL, dC) the levels the points use, sorted."""
    return [sorted({float(p[i]) for p in points}) for i in range(3)]


def deviation(point: Sequence[float]) -> tuple[float, float, float]:
    """(dR_rel, dL_rel, dC_rel) of a grid point given in multiples of the box."""
    return tuple(round(s * b, 12) for s, b in zip(point, BOX, strict=True))


def inside_box(point: Sequence[float]) -> bool:
    return all(abs(s) <= 1.0 for s in point)


def sweep_jobs(
    controllers: Sequence[str], points: Sequence[Sequence[float]], scenario: str = SCENARIO
) -> list[Job]:
    return [Job(scenario, c, uncertainty=deviation(p)) for c in controllers for p in points]


def sweep_rows(
    runs: Runs,
    controllers: Sequence[str],
    points: Sequence[Sequence[float]],
    scenario: str = SCENARIO,
) -> list[dict[str, Any]]:
    """One row per controller and grid point (a point not run: its numbers None)."""
    rows = []
    for c in controllers:
        for p in points:
            job = Job(scenario, c, uncertainty=deviation(p))
            d = runs.dg(job)
            s = runs.summary(job)
            rows.append(
                {
                    "controller": c,
                    "levels": list(p),
                    "deviation": dict(
                        zip(("dR_rel", "dL_rel", "dC_rel"), deviation(p), strict=True)
                    ),
                    "inside_box": inside_box(p),
                    "run": job.label if job in runs else None,
                    "error": runs.error(job),
                    "thd_percent": number(d["thd_percent"]) if d else None,
                    "violations": d["constraint_violations"] if d else None,
                    "fallbacks": d["fallbacks"] if d else None,
                    "status": s["status"] if s else None,
                    "w_coverage": w_coverage(d),
                }
            )
    return rows


def robustness_sweep(
    controllers: Sequence[str] = CONTROLLERS,
    points: Sequence[Sequence[float]] = FULL_POINTS,
    scenario: str = SCENARIO,
    workers: int = 2,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run the sweep over ``points`` (multiples of the box, e.g. :func:`box_grid`) in its
    own worker pool and return its rows (:func:`sweep_rows`)."""
    done = run_jobs(sweep_jobs(controllers, points, scenario), workers, progress)
    return sweep_rows(Runs(done), controllers, points, scenario)


def jobs(quick: bool) -> list[Job]:
    return sweep_jobs(CONTROLLERS, QUICK_POINTS if quick else FULL_POINTS)


def results(runs: Runs, quick: bool) -> dict[str, Any]:
    points = QUICK_POINTS if quick else FULL_POINTS
    rows = sweep_rows(runs, CONTROLLERS, points)
    return {
        "scenario": SCENARIO,
        "box": dict(zip(("dR_rel", "dL_rel", "dC_rel"), BOX, strict=True)),
        "levels": axis_levels(points),
        "rows": rows,
        "per_controller": {
            c: _verdict([r for r in rows if r["controller"] == c]) for c in CONTROLLERS
        },
    }


def _verdict(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per controller: the box vertices run, how many stayed without violation, the worst
    THD inside the box and the points beyond it with violations."""
    vertices = [r for r in rows if all(abs(s) == 1.0 for s in r["levels"])]
    ran = [r for r in vertices if r["violations"] is not None]
    inside = [r["thd_percent"] for r in rows if r["inside_box"] and r["thd_percent"] is not None]
    return {
        "box_vertices_run": len(ran),
        "box_vertices_without_violation": sum(1 for r in ran if r["violations"] == 0),
        "worst_thd_inside_box": max(inside) if inside else None,
        "points_beyond_box_with_violations": sum(
            1 for r in rows if not r["inside_box"] and (r["violations"] or 0) > 0
        ),
    }
