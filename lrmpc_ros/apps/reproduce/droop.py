"""The two-DG droop case (paper Sec. "Droop Control for Power Sharing", Figs. Droop, VF).

Per controller: the steady-state P and Q sharing ratios against the droop lines' m2/m1
and n2/n1 (eq. droop), each DG's frequency against its droop line, the load-bus voltage
and frequency, and the voltage THD of each DG at its droop frequency; all read from the
run's summary (apps/analysis/sharing.py computes them).
"""

from __future__ import annotations

from typing import Any

from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.runs import Runs, number

SCENARIO = "two-dg-droop"
CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")
#: --quick: one controller without the GP estimator (a quarter of lrmpc's run time)
QUICK_CONTROLLERS = ("mpc",)


def figure_controller(quick: bool) -> str:
    """The run the droop figure draws: the paper's lrmpc (--quick: the one run)."""
    return QUICK_CONTROLLERS[0] if quick else CONTROLLERS[0]


def jobs(quick: bool) -> list[Job]:
    return [
        Job(SCENARIO, c, series=c == figure_controller(quick))
        for c in (QUICK_CONTROLLERS if quick else CONTROLLERS)
    ]


def _row(runs: Runs, controller: str) -> dict[str, Any]:
    job = Job(SCENARIO, controller)
    s = runs.summary(job)
    row: dict[str, Any] = {"controller": controller, "run": job.label if job in runs else None}
    if not s:
        return row | {"error": runs.error(job)}
    sh = s["sharing"]
    row |= {
        "error": None,
        "window_s": sh["window_s"],
        "p_ratio": number(sh["p_ratio"]),
        "p_ratio_expected": number(sh["p_ratio_expected"]),
        "q_ratio": number(sh["q_ratio"]),
        "q_ratio_expected": number(sh["q_ratio_expected"]),
        "dgs": {
            dg: {
                "p_kw": _kilo(v["p_w"]),
                "q_kvar": _kilo(v["q_var"]),
                "f_hz": number(v["f_hz"]),
                "f_minus_droop_line_hz": number(v["f_minus_droop_line_hz"]),
                "thd_percent": number(s["dgs"][dg]["thd_percent"]),
                "fallbacks": s["dgs"][dg]["fallbacks"],
            }
            for dg, v in sh["per_dg"].items()
        },
        "buses": {
            b: {
                "v_pu": number(v["v_pu"]),
                "f_hz": number(v["f_hz"]),
                "thd_percent": number(v["thd_percent"]),
            }
            for b, v in s["network"]["buses"].items()
        },
    }
    return row


def _kilo(v: Any) -> float | None:
    x = number(v)
    return x / 1e3 if x is not None else None


def results(runs: Runs, quick: bool) -> dict[str, Any]:
    return {
        "scenario": SCENARIO,
        "figure_controller": figure_controller(quick),
        "rows": [_row(runs, c) for c in CONTROLLERS],
    }
