"""What a QP solver returns for one solve (osqp_solver.py, daqp_solver.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SolverResult"]


@dataclass(slots=True)
class SolverResult:
    """One solve: accepted (the solver module says when), the solver's status name, the
    primal solution z in the solver's variables, its iterations, its own solve time [us]
    and its objective value 1/2 z^T P z + q^T z."""

    accepted: bool
    status: str
    z: np.ndarray
    iterations: int
    solve_time_us: float
    objective: float
