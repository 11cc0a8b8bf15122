"""Options of the tube MPC: design choices, the QP's solver and its settings, fallbacks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TubeMPCOptions"]

_CHOICES = {
    "initial_constraint": ("inner", "rpi", "measured"),
    "terminal": ("polytope", "equality", "none"),
    "cost": ("offset_free", "paper"),
    "stage_reference": ("steady", "trajectory"),
    "solver": ("daqp", "osqp"),
    "formulation": ("condensed", "sparse"),
}
_NON_NEGATIVE = ("backoff", "eps_abs", "eps_rel", "candidate_tol", "aux_regularisation")


@dataclass(frozen=True)
class TubeMPCOptions:
    """Options of :class:`~lrmpc_ros.tube.TubeMPC` (all have working defaults).

    Design (:mod:`~lrmpc_ros.tube.design`):

    tube: False gives the plain nominal MPC (S = {0}, no tightening, x~_0 = x_t).
    K: ancillary gain (m, n) with u = u~ + K (x - x~); default LQR of (Q_K, R_K).
    Q_K, R_K: weights of the ancillary LQR (default: the MPC's Q, R).
    P: terminal weight; default the DARE solution (K = LQR(Q, R)), else the Lyapunov
        solution P = Q + K^T R K + A_K^T P A_K for the given K.
    initial_constraint: 'inner' | 'rpi' | 'measured' (Omega_0, see docs/tube.md section 5).
    initial_set_order: k of the inner set c_S (+) F_k(W), 1 <= k <= s.
    terminal: 'polytope' (X_f = theta O, terminal.py) | 'equality' (x~_N = x_r) | 'none'.
    terminal_design_point: (r, w_bar) used to shape O (default: Chebyshev centres).
    terminal_k_max: iteration cap of the maximal-invariant-set computation.
    state_scale, input_scale: positive vectors for the internal scaling (default: the
        half-widths of the constraint sets' interval hulls; for an unbounded state the
        one-step effect of the largest input (|B| s_u)_i, else 1).
    mrpi_eps_rel, mrpi_s, mrpi_weights: passed to ParametricMRPI.
    backoff: extra tightening of every scaled, normalised constraint row (default
        50 max(eps_abs, eps_rel), :attr:`backoff_value`): it covers the solver tolerance
        (so the true constraints hold without tolerance) and, in 'rpi' mode, the slack
        gamma of the initial set.

    QP (:mod:`~lrmpc_ros.tube.qp`, :mod:`~lrmpc_ros.tube.condensing`, the solvers):

    solver: 'daqp' (default; dual active set, exact, :mod:`~lrmpc_ros.tube.daqp_solver`)
        | 'osqp' (ADMM, :mod:`~lrmpc_ros.tube.osqp_solver`).
    formulation: 'condensed' (default; the nominal states eliminated) | 'sparse' (all
        of x~_0..x~_N as variables; OSQP only: the sparse Hessian is singular wherever
        a state has no weight, which DAQP's dense factorisation cannot take).
    cost: 'offset_free' (u~ - u_r) | 'paper' (literal ||u~||_R).
    stage_reference: 'steady' (x_r,k, u_r,k: the steady state of w_bar_k, Lemma 1) |
        'trajectory' (the nominal trajectory closest to them under the previewed
        w_bar_0..N-1, :mod:`~lrmpc_ros.tube.stage_reference`; the same for a constant
        w_bar).
    reference_input_weight: rho > 0 of 'trajectory': weight of ||u_k - u_r,k||_R^2
        relative to the state's ||x_k - x_r,k||_Q^2 in that fit.
    aux_regularisation: weight of ||mu^||^2 on the (scaled) auxiliary variables of the
        initial constraint (tie-breaker: makes the QP strictly convex in them; ADMM
        stalls without it).
    eps_abs, eps_rel, max_iter, check_termination, adaptive_rho_interval, rho: OSQP
        settings; max_iter_cold applies to the first solve and the first one after an
        ancillary fallback (no usable warm start); time_limit [s] > 0 caps the solve time
        (0: no cap). DAQP takes max(max_iter, max_iter_cold) as its iteration limit and
        the time limit; its tolerances are its own (an active-set solution is exact).
        An OSQP solve that stops on either limit triggers the fallback unless its
        primal residual is small (accept_inaccurate).
    eps_infeasible: OSQP's eps_prim_inf / eps_dual_inf. Smaller than OSQP's 1e-4 default:
        with 1e-4, nearly active QPs at a constraint boundary were declared infeasible;
        a truly infeasible QP is then stopped by max_iter instead.
    accept_inaccurate: treat every OSQP 'solved inaccurate' as a success. By default a
        solve that stopped at max_iter / 'inaccurate' is still used if its primal
        residual is below backoff / 4 (feasible up to what the backoff covers; the plan
        may be slightly suboptimal, which neither safety nor Theorem 1 needs).
    fast_api: call OSQP's compiled solver object directly (skips ~20 us of Python
        wrapper per step); falls back to the public API if unavailable.

    Fallbacks (:mod:`~lrmpc_ros.tube.fallback`):

    candidate_tol: relative slack (plus the backoff) of the tube check of the Theorem 1
        candidate.
    """

    tube: bool = True
    K: np.ndarray | None = None
    Q_K: np.ndarray | None = None
    R_K: np.ndarray | None = None
    P: np.ndarray | None = None
    initial_constraint: str = "inner"
    initial_set_order: int = 1
    terminal: str = "polytope"
    terminal_design_point: tuple | None = None
    cost: str = "offset_free"
    stage_reference: str = "steady"
    reference_input_weight: float = 1e-3
    solver: str = "daqp"
    formulation: str = "condensed"
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    mrpi_eps_rel: float = 1e-3
    mrpi_s: int | None = None
    mrpi_weights: np.ndarray | None = None
    backoff: float | None = None
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    max_iter_cold: int = 20000
    time_limit: float = 0.0
    check_termination: int = 5
    adaptive_rho_interval: int = 25
    rho: float = 0.1
    accept_inaccurate: bool = False
    candidate_tol: float = 1e-6
    fast_api: bool = True
    terminal_k_max: int = 200
    aux_regularisation: float = 1e-4
    eps_infeasible: float = 1e-6

    def __post_init__(self) -> None:
        for name, allowed in _CHOICES.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"options.{name} must be one of {allowed}, got {value!r}")
        for name in _NON_NEGATIVE:
            value = getattr(self, name)
            if value is None and name == "backoff":
                continue
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"options.{name} must be finite and >= 0")
        if not (np.isfinite(self.reference_input_weight) and self.reference_input_weight > 0):
            raise ValueError("options.reference_input_weight must be finite and > 0")
        if self.solver == "daqp" and self.formulation != "condensed":
            raise ValueError("options.solver 'daqp' needs options.formulation 'condensed'")

    @property
    def backoff_value(self) -> float:
        """The backoff b of every tightened row (scaled, row-normalised units)."""
        if self.backoff is None:
            return 50.0 * max(self.eps_abs, self.eps_rel)
        return float(self.backoff)
