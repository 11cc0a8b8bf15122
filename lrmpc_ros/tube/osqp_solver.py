"""OSQP for the sparse QP of qp.py: set-up once, then update (q, l, u) and solve per step.

Settings (docs/tube.md section 6): polishing off, warm starting on, eps_abs / eps_rel,
check_termination, adaptive_rho_interval, rho, eps_prim_inf = eps_dual_inf =
``eps_infeasible``, max_iter (``max_iter_cold`` for a solve without a usable warm start),
optional time_limit. With ``fast_api`` the compiled solver object is called directly
(the Python wrapper's ``solve`` builds an info namespace every call, about 20 us).

Acceptance: 'solved', or a solve stopped at max_iter / time limit / 'solved inaccurate'
whose primal residual is at most ``prim_res_ok`` (or any 'solved inaccurate' with
``accept_inaccurate``).
"""

from __future__ import annotations

import numpy as np
import osqp

from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.solver_result import SolverResult

__all__ = ["INFINITY", "OSQPSolver"]

#: OSQP's infinity: a bound at or beyond it is no bound
INFINITY = float(osqp.constant("OSQP_INFTY"))
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_NEAR_SOLVED = (
    _SOLVED_INACCURATE,
    int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
    int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED),
)
_STATUS_NAMES = {int(v): k for k, v in osqp.SolverStatus.__members__.items()}


class OSQPSolver:
    """The OSQP problem ``min 1/2 z^T P z + q^T z, lower <= A z <= upper``, fixed P, A."""

    def __init__(self, P, q, A, lower, upper, options: TubeMPCOptions, prim_res_ok: float):
        o = options
        self._solver = osqp.OSQP()
        self._solver.setup(
            P,
            q,
            A,
            lower,
            upper,
            verbose=False,
            polishing=False,
            warm_starting=True,
            eps_abs=o.eps_abs,
            eps_rel=o.eps_rel,
            max_iter=o.max_iter,
            check_termination=o.check_termination,
            adaptive_rho_interval=o.adaptive_rho_interval,
            rho=o.rho,
            eps_prim_inf=o.eps_infeasible,
            eps_dual_inf=o.eps_infeasible,
            **({"time_limit": float(o.time_limit)} if o.time_limit > 0 else {}),
        )
        self._fast = None
        if o.fast_api:
            core = getattr(self._solver, "_solver", None)
            if core is not None and all(
                hasattr(core, a) for a in ("update_data_vec", "solve", "info", "solution")
            ):
                self._fast = core
        self._max_iter = o.max_iter
        self._max_iter_cold = max(o.max_iter_cold, o.max_iter)
        self._accept_inaccurate = bool(o.accept_inaccurate)
        self._prim_res_ok = prim_res_ok
        self._cold = True

    @property
    def uses_fast_api(self) -> bool:
        return self._fast is not None

    def cold_start(self) -> None:
        """The next solve has no usable warm start: allow it ``max_iter_cold`` iterations."""
        self._cold = True

    def warm_start(self, z: np.ndarray) -> None:
        self._solver.warm_start(x=z)

    def solve(self, q, lower, upper) -> SolverResult:
        """Update the vectors, solve from the warm start."""
        cold = self._cold
        if cold:
            self._solver.update_settings(max_iter=self._max_iter_cold)
        fast = self._fast
        if fast is not None:
            fast.update_data_vec(q=q, l=lower, u=upper)
            fast.solve()
            info = fast.info
            z = fast.solution.x
        else:
            self._solver.update(q=q, l=lower, u=upper)
            res = self._solver.solve(raise_error=False)
            info = res.info
            z = res.x
        status = info.status_val
        if cold:
            self._solver.update_settings(max_iter=self._max_iter)
            self._cold = False
        accepted = status == _SOLVED or (
            status in _NEAR_SOLVED
            and (
                info.prim_res <= self._prim_res_ok
                or (self._accept_inaccurate and status == _SOLVED_INACCURATE)
            )
        )
        return SolverResult(
            accepted=accepted,
            status=_STATUS_NAMES.get(int(status), str(status)),
            z=z,
            iterations=info.iter,
            solve_time_us=info.solve_time * 1e6,
            objective=info.obj_val,
        )
