"""Tables II-IV and the Sec. V-A case: our voltage THD beside the paper's, per controller.

Every number is the summary of a full run of the shipped scenario file with the shipped
config (no per-scenario setting). Beside THD the rows carry what explains it: fallbacks,
violations, the mean v_d tightening of the tube and ``w_coverage`` where the summary has
it, so the tube table (lrmpc against rmpc margin) comes from the same runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lrmpc_ros.apps.reproduce.jobs import Job, shipped_scenario
from lrmpc_ros.apps.reproduce.paper_values import paper_thd
from lrmpc_ros.apps.reproduce.runs import Runs, margin_mean, number, w_coverage

CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")
TABLE_II_CASES = (
    "table2-5-7-11-thd30.83",
    "table2-5-7-11-thd41.69",
    "table2-5-7-11-thd51.39",
    "table2-5-11-13-thd31.49",
    "table2-5-11-13-thd44.62",
    "table2-5-11-13-thd52.71",
)
#: the one scenario whose runs the figures draw (dq voltages, GP band, tube margins)
FIGURE_SCENARIO = "single-dg-harmonic"


@dataclass(frozen=True)
class PaperTable:
    name: str
    title: str
    cases: tuple[str, ...]
    controllers: tuple[str, ...]
    quick_cases: tuple[str, ...]


TABLES = (
    PaperTable(
        "Table II",
        "nonlinear load with 5th/7th/11th and 5th/11th/13th harmonics",
        TABLE_II_CASES,
        CONTROLLERS,
        (TABLE_II_CASES[0],),
    ),
    PaperTable(
        "Table III",
        "5th/7th/11th harmonics at 38 % current THD, with the PI controller",
        ("table3-5-7-11-thd38",),
        CONTROLLERS,
        ("table3-5-7-11-thd38",),
    ),
    PaperTable(
        "Table IV",
        "constant-power load with the 5th/7th harmonic load",
        ("single-dg-cpl",),
        ("lrmpc", "rmpc", "pi"),
        ("single-dg-cpl",),
    ),
    PaperTable(
        "Sec. V-A",
        "5th/7th harmonic load (the text's LRMPC value)",
        (FIGURE_SCENARIO,),
        CONTROLLERS,
        (FIGURE_SCENARIO,),
    ),
)


def load_description(scenario: str) -> str:
    """The harmonic load(s) of ``scenario`` as the paper names a case: orders, current THD
    and the fundamental rating (read from the scenario file)."""
    sc = shipped_scenario(scenario)
    parts = [
        f"{'/'.join(map(str, ld.orders))} at {ld.thd:g} % ({ld.S1 / 1e3:g} kVA)"
        for ld in sc.loads
        if ld.type == "harmonic"
    ]
    extra = [f"CPL {ld.P / 1e3:g} kW" for ld in sc.loads if ld.type == "constant_power"]
    return ", ".join(parts + extra)


def jobs(quick: bool) -> list[Job]:
    out = []
    for table in TABLES:
        for case in table.quick_cases if quick else table.cases:
            out += [Job(case, c, series=case == FIGURE_SCENARIO) for c in table.controllers]
    return out


def _row(runs: Runs, table: PaperTable, case: str, controller: str) -> dict[str, Any]:
    job = Job(case, controller)
    d = runs.dg(job)
    ours = runs.thd(job)
    paper = paper_thd(case, controller)
    return {
        "table": table.name,
        "scenario": case,
        "load": load_description(case),
        "controller": controller,
        "run": job.label if job in runs else None,
        "error": runs.error(job),
        "thd_percent": ours,
        "paper_thd_percent": paper,
        "difference": ours - paper if ours is not None and paper is not None else None,
        "passive_thd_percent": runs.passive_thd(job),
        "fallbacks": d["fallbacks"] if d else None,
        "violations": d["constraint_violations"] if d else None,
        "v_d_margin_mean": margin_mean(d),
        "v_d_margin_steady": margin_mean(d, stat="mean_thd_window"),
        "w_coverage": w_coverage(d),
        "design_w_share": number(d.get("design_w_share")) if d else None,
        "w_coverage_learned": number(d.get("w_coverage_learned")) if d else None,
    }


def _ranking(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per case: the controllers from lowest to highest THD, ours and the paper's."""
    out = {}
    for case in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == case]
        ours = sorted(
            (r for r in mine if r["thd_percent"] is not None), key=lambda r: r["thd_percent"]
        )
        paper = sorted(
            (r for r in mine if r["paper_thd_percent"] is not None),
            key=lambda r: r["paper_thd_percent"],
        )
        out[case] = {
            "ours": [r["controller"] for r in ours],
            "paper": [r["controller"] for r in paper],
            "lrmpc_lowest": ours[0]["controller"] == "lrmpc" if ours else None,
            "lrmpc_at_or_below_passive": _at_or_below_passive(mine),
        }
    return out


def _at_or_below_passive(rows: list[dict[str, Any]]) -> bool | None:
    """Whether lrmpc's THD is at most the bare filter's with lrmpc's own load current."""
    lr = [r for r in rows if r["controller"] == "lrmpc" and r["thd_percent"] is not None]
    if not lr or lr[0]["passive_thd_percent"] is None:
        return None
    return lr[0]["thd_percent"] <= lr[0]["passive_thd_percent"]


def _tube(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per case run with both: lrmpc's mean v_d margin against rmpc's, and the ratio."""
    out = []
    for case in dict.fromkeys(r["scenario"] for r in rows):
        by = {r["controller"]: r for r in rows if r["scenario"] == case}
        a = by.get("lrmpc", {}).get("v_d_margin_mean")
        b = by.get("rmpc", {}).get("v_d_margin_mean")
        a_s = by.get("lrmpc", {}).get("v_d_margin_steady")
        b_s = by.get("rmpc", {}).get("v_d_margin_steady")
        if a is None or b is None:
            continue
        out.append(
            {
                "scenario": case,
                "lrmpc_v_d_margin_mean": a,
                "rmpc_v_d_margin_mean": b,
                "ratio": a / b if b else None,
                "ratio_thd_window": a_s / b_s if a_s is not None and b_s else None,
                "lrmpc_w_coverage": by["lrmpc"]["w_coverage"],
                # each step on the design W has rmpc's margin: the run's ratio is >= this
                "lrmpc_design_w_share": by["lrmpc"].get("design_w_share"),
                "lrmpc_w_coverage_learned": by["lrmpc"].get("w_coverage_learned"),
                "rmpc_w_coverage": by["rmpc"]["w_coverage"],
            }
        )
    return out


def results(runs: Runs) -> dict[str, Any]:
    """Every table's rows (a case not run in --quick keeps the paper's values, ours None),
    the ranking per case and the tube-margin comparison."""
    tables = []
    for table in TABLES:
        rows = [_row(runs, table, case, c) for case in table.cases for c in table.controllers]
        tables.append(
            {"name": table.name, "title": table.title, "rows": rows, "ranking": _ranking(rows)}
        )
    all_rows = [r for t in tables for r in t["rows"]]
    return {"tables": tables, "tube": _tube(all_rows)}
