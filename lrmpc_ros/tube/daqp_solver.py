"""DAQP (a dual active-set solver) for the condensed QP of condensing.py.

One ``daqp.Model`` workspace is set up once with the dense H and A; a step updates only
f and the bounds and solves. The workspace keeps the active set of the previous solve, so
each solve starts from it (the warm start of an active-set method; in steady state the
active set rarely changes and a solve takes one or two iterations). After a failed solve
or a fallback the active set is cleared (``cold_start`` / ``warm_start``): the next solve
starts from the unconstrained optimum.

An active-set method ends on an exact solution of the KKT system of its final active
set, so the result does not depend on iteration tolerances the way ADMM's does.
Acceptance: DAQP's exit flag is "optimal" (every bound then holds to DAQP's primal_tol),
and no bound is crossed: DAQP does not detect l_i > u_i (an infeasible step whose
tightened bounds cross) and reports the solution of the other rows as optimal, so a step
with crossed bounds is rejected here before the solve.
"""

from __future__ import annotations

import daqp
import numpy as np

from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.solver_result import SolverResult

__all__ = ["DAQPSolver"]

#: DAQP's exit flags (its documentation), for the status names
_EXIT_NAMES = {
    1: "OPTIMAL",
    2: "SOFT_OPTIMAL",
    -1: "INFEASIBLE",
    -2: "CYCLING",
    -3: "UNBOUNDED",
    -4: "ITERATION_LIMIT",
    -5: "NONCONVEX",
    -6: "OVERDETERMINED_INITIAL",
    -7: "TIME_LIMIT",
}
_CROSSED_BOUNDS = "CROSSED_BOUNDS"


class DAQPSolver:
    """``min 1/2 v^T H v + f^T v, lower <= [I 0; A] v <= upper``: the first ``n_bounds``
    entries of the bound vectors are simple bounds on the first variables (DAQP's
    convention), the rest belong to the rows of A."""

    def __init__(self, H, f, A, lower, upper, n_bounds: int, options: TubeMPCOptions):
        self._model = daqp.Model()
        A = np.ascontiguousarray(A, dtype=float)
        self._sense_cold = np.zeros(n_bounds + A.shape[0], dtype=np.int32)
        flag, _ = self._model.setup(
            np.ascontiguousarray(H, dtype=float),
            np.asarray(f, dtype=float),
            A,
            np.asarray(upper, dtype=float),
            np.asarray(lower, dtype=float),
            self._sense_cold,
        )
        if flag < 0:
            raise ValueError(f"DAQP set-up failed (exit flag {flag}): H must be positive definite")
        settings = {"iter_limit": int(max(options.max_iter, options.max_iter_cold))}
        if options.time_limit > 0:
            settings["time_limit"] = float(options.time_limit)
        self._model.settings = settings
        self._no_solution = np.full(A.shape[1], np.nan)
        self._cold = False

    def cold_start(self) -> None:
        """The next solve starts from an empty active set."""
        self._cold = True

    def warm_start(self, v: np.ndarray) -> None:
        """A fallback plan replaces the last solution: its active set is not DAQP's, so
        the next solve starts from an empty one (v is not used)."""
        self._cold = True

    def solve(self, f, lower, upper) -> SolverResult:
        """Update f and the bounds, solve from the previous active set."""
        if (lower > upper).any():
            self._cold = True
            return SolverResult(False, _CROSSED_BOUNDS, self._no_solution, 0, 0.0, np.nan)
        model = self._model
        if self._cold:
            model.update(f=f, bupper=upper, blower=lower, sense=self._sense_cold)
            self._cold = False
        else:
            model.update(f=f, bupper=upper, blower=lower)
        v, fval, flag, info = model.solve()
        accepted = flag == 1
        if not accepted:
            self._cold = True
        return SolverResult(
            accepted=accepted,
            status="OPTIMAL" if accepted else _EXIT_NAMES.get(flag, str(flag)),
            z=v,
            iterations=info["iterations"],
            solve_time_us=info["solve_time"] * 1e6,
            objective=fval,
        )
