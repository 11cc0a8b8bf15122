"""The paper's published voltage THD values, printed beside ours (never a target).

Voltage THD [%] per scenario file and controller, as printed in the paper: Table II
(5/7/11 and 5/11/13 harmonic loads at six current THDs, LRMPC / RMPC / MPC), Table III
(5/7/11 at 38 %, with PI), Table IV (constant-power load, LRMPC / RMPC / PI) and the text
of Sec. V-A (LRMPC on the 5/7 harmonic case). A controller the paper does not report on
a case is absent. The package reads these values only to print them beside a computed
one with the difference, and to read where they lie on the rating sweep's curves.
"""

from __future__ import annotations

PAPER_THD_PERCENT: dict[str, dict[str, float]] = {
    "table2-5-7-11-thd30.83": {"lrmpc": 1.97, "rmpc": 2.02, "mpc": 3.58},
    "table2-5-7-11-thd41.69": {"lrmpc": 2.03, "rmpc": 2.07, "mpc": 3.67},
    "table2-5-7-11-thd51.39": {"lrmpc": 2.07, "rmpc": 2.15, "mpc": 3.91},
    "table2-5-11-13-thd31.49": {"lrmpc": 2.02, "rmpc": 2.11, "mpc": 3.62},
    "table2-5-11-13-thd44.62": {"lrmpc": 2.12, "rmpc": 2.24, "mpc": 3.76},
    "table2-5-11-13-thd52.71": {"lrmpc": 2.21, "rmpc": 2.36, "mpc": 4.02},
    "table3-5-7-11-thd38": {"lrmpc": 2.01, "rmpc": 2.08, "mpc": 3.62, "pi": 3.74},
    "single-dg-cpl": {"lrmpc": 2.39, "rmpc": 2.48, "pi": 3.95},
    "single-dg-harmonic": {"lrmpc": 2.01},
}


def paper_thd(scenario: str, controller: str) -> float | None:
    """The paper's voltage THD [%] of ``controller`` on ``scenario``; None if not reported."""
    return PAPER_THD_PERCENT.get(scenario, {}).get(controller)
