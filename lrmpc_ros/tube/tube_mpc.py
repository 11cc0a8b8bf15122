"""Tube-based robust MPC (RMPC / LRMPC, Algorithm 1): a design, a QP and the fallbacks.

* :class:`~lrmpc_ros.tube.design.TubeDesign` (design.py): the frozen design - scaling,
  K, P, the tube S, the tightening maps, Omega_0, X_f = theta O, the steady-state maps.
* :class:`~lrmpc_ros.tube.qp.TubeQP` (qp.py): eq. (OptimFinal) as a sparse QP on OSQP,
  its data an affine function y = y0 + M_y d of the step data d (step_data.py).
* :class:`~lrmpc_ros.tube.fallback.Fallbacks` (fallback.py): Theorem 1's candidate
  (eq. (nextsol)) and the saturated ancillary law.

:meth:`TubeMPC.make_step` is Algorithm 1, steps 2-7: take the data (x_t, r, the learned mean
mu* and the half-widths of W-hat_1), re-tighten the constraints with them (one
mat-vec), solve, accept the plan or fall back, and apply
``u = u~*_0 + K (x_t - x~*_0)`` (eq. (FeedPol)). ``tube=False`` gives the plain
nominal MPC with the same interface.
"""

from __future__ import annotations

import math
import time
from enum import Enum
from typing import NamedTuple

import numpy as np

from lrmpc_ros.common import status
from lrmpc_ros.tube.design import Constraints, TubeDesign
from lrmpc_ros.tube.disturbance import BoxDisturbance
from lrmpc_ros.tube.fallback import Fallbacks
from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.qp import QPSolution, TubeQP
from lrmpc_ros.tube.step_data import StepData

__all__ = ["StepResult", "StepStatus", "TubeMPC"]


class StepStatus(str, Enum):
    """Which input was applied: the QP optimum, the Theorem 1 candidate, the ancillary law."""

    OPTIMAL = status.OPTIMAL
    CANDIDATE = status.CANDIDATE
    ANCILLARY = status.ANCILLARY


class StepResult(NamedTuple):
    """Outcome of one :meth:`TubeMPC.make_step` (immutable; a named tuple: about 4 us
    cheaper to build than a frozen dataclass of these 13 fields).

    u: applied input (always finite). x_nom_0, u_nom_0: x~_0, u~_0 of the plan used.
    status: 'optimal' | 'candidate' | 'ancillary'. solver_status: the solver's status
    name (or 'forced:<kind>'). qp_time_us: the wall time of the call into the solver
    (its data update included); step_time_us: the whole step. iterations: the solver's.
    margins_x, margins_u: tightening h_S(F_i), h_S(K^T G_i) of every state / input
    constraint row (original units; rows are further shifted by F c_S for a non-centred
    W). solution: the QP solution applied (None on a fallback); :attr:`objective`: its
    cost of eq. (OptimFinal) (nan on a fallback). theta_f: terminal set scaling.
    fallback_count: cumulative fallbacks.
    """

    u: np.ndarray
    x_nom_0: np.ndarray
    u_nom_0: np.ndarray
    status: StepStatus
    solver_status: str
    qp_time_us: float
    step_time_us: float
    iterations: int
    margins_x: np.ndarray
    margins_u: np.ndarray
    solution: QPSolution | None
    theta_f: float
    fallback_count: int

    @property
    def objective(self) -> float:
        """The cost of eq. (OptimFinal) of the applied plan (nan on a fallback)."""
        return self.solution.objective if self.solution is not None else math.nan


class TubeMPC:
    """Tube-based robust MPC (RMPC / LRMPC) and, with ``tube=False``, plain nominal MPC.

    Parameters
    ----------
    model : object (or dict) with A (n,n), B (n,m), E (n,q), C (p,n): x+ = A x + B u + E w.
    constraints : :class:`Constraints` (Box or Polytope for X and U).
    disturbance : :class:`BoxDisturbance` (W = E W_1 (+) W_2), or None (W = {0}).
    N : horizon. Q (n,n) >= 0, R (m,m) > 0: stage weights.
    options : :class:`TubeMPCOptions`.

    Attributes: ``design`` (:class:`TubeDesign`; K, P, A_K, mrpi and terminal are also
    attributes here), ``qp`` (:class:`TubeQP`), status_counts, fallback_count.
    """

    def __init__(
        self,
        model,
        constraints: Constraints | None = None,
        disturbance: BoxDisturbance | None = None,
        N: int = 5,
        Q=None,
        R=None,
        options: TubeMPCOptions | None = None,
    ):
        options = options if options is not None else TubeMPCOptions()
        if not isinstance(options, TubeMPCOptions):
            raise ValueError("options must be a TubeMPCOptions")
        self.options = options
        self.design = ds = TubeDesign.build(model, constraints, disturbance, N, Q, R, options)
        self._data = StepData(ds.n, ds.p, ds.q, ds.N, ds.hw_ref)
        self.qp = TubeQP(ds, self._data, options)
        self._fallbacks = Fallbacks(ds, options.candidate_tol)
        self.status_counts = {s.value: 0 for s in StepStatus}
        self.fallback_count = 0

    # ------------------------------------------------------------------ the design
    @property
    def K(self) -> np.ndarray:
        """Ancillary gain, u = u~ + K (x - x~) (eq. (FeedPol))."""
        return self.design.K

    @property
    def P(self) -> np.ndarray:
        """Terminal weight."""
        return self.design.P

    @property
    def A_K(self) -> np.ndarray:
        """A + B K (eq. (Ak)), Schur."""
        return self.design.A_K

    @property
    def mrpi(self):
        """The tube S(hw) (:class:`ParametricMRPI`; its ``report``: s, alpha, epsilon)."""
        return self.design.mrpi

    @property
    def terminal(self):
        """X_f = theta O (:class:`ScaledTerminalSet`), or None."""
        return self.design.terminal

    # ------------------------------------------------------------------ Algorithm 1
    def make_step(
        self, x_t, r, w_mean_seq=None, w1_halfwidths=None, w2_halfwidths=None
    ) -> StepResult:
        """One control step (Algorithm 1, steps 2-7).

        x_t (n,): measured state. r (p,): reference for C x. w_mean_seq (N, q) or (q,):
        predicted disturbance mean w_bar_0..w_bar_{N-1} (feed-forward; None = 0). Beyond
        the horizon the mean is held at w_bar_{N-1} (terminal steady state).
        w1_halfwidths (q,): current half-widths of W_1 (LRMPC: W-hat_1); w2_halfwidths
        (n,): current half-widths L2 of the W_2 box (LRMPC: learned from the realised model
        error); None = the design value.

        Returns a :class:`StepResult`. If the solver does not return a finite solution
        it accepts, the Theorem 1 candidate is applied if it exists and the measured
        state is inside its tube; otherwise the ancillary law, saturated to U.
        """
        t0 = time.perf_counter()
        x = self._data.load(x_t, r, w_mean_seq, w1_halfwidths, w2_halfwidths)
        self.qp.update(self._data.d)  # X (-) S, U (-) K S for the current W-hat
        solution = self.qp.solve()
        if solution.forced == "no_candidate":
            self._fallbacks.forget()
        u = self._feedback(solution, x) if solution.accepted else None
        solver_status = solution.status
        applied = solution if u is not None else None
        if applied is not None:
            state, x0, u0 = StepStatus.OPTIMAL, solution.x_nom_0, solution.u_nom_0
            self._fallbacks.remember(solution, self._data.W[-1].copy(), self._data.hw.copy())
        else:
            if solution.accepted and solution.forced is None:
                solver_status += "_NON_FINITE"
            u, x0, u0, state = self._fall_back(x)
            self.fallback_count += 1
        self.status_counts[state.value] += 1
        margins_x, margins_u = self.qp.margins()
        return StepResult(
            u=u,
            x_nom_0=x0,
            u_nom_0=u0,
            status=state,
            solver_status=solver_status,
            qp_time_us=solution.qp_time_us,
            step_time_us=(time.perf_counter() - t0) * 1e6,
            iterations=solution.iterations,
            margins_x=margins_x,
            margins_u=margins_u,
            solution=applied,
            theta_f=self.qp.theta,
            fallback_count=self.fallback_count,
        )

    def _feedback(self, solution: QPSolution, x) -> np.ndarray | None:
        """u = u~*_0 + K (x_t - x~*_0) (eq. (FeedPol)), or None if not finite."""
        u = solution.u_nom_0 + self.design.K @ (x - solution.x_nom_0)
        return u if all(map(math.isfinite, u.tolist())) else None

    def _fall_back(self, x):
        """(u, x~_0, u~_0, status) of the candidate, else of the ancillary law."""
        candidate = self._fallbacks.candidate(x)
        if candidate is not None:
            u, X, U = candidate
            self.qp.warm_start(X, U)
            return u, X[0].copy(), U[0].copy(), StepStatus.CANDIDATE
        x_r, u_r = self.qp.stage_reference()
        u = self._fallbacks.ancillary(x, x_r, u_r)
        self.qp.cold_start()
        return u, x.copy(), u.copy(), StepStatus.ANCILLARY

    def force_failure(self, kind: str, times: int = 1) -> None:
        """Make the next ``times`` solves fail (tests of the fallbacks).

        kind: 'infeasible', 'max_iter', 'non_finite' (solution replaced by NaN),
        'no_candidate' (infeasible and the stored plan dropped: ancillary law).
        """
        self.qp.force_failure(kind, times)

    def reset(self) -> None:
        """A new run: forget the stored plan (the next fallback is the ancillary law), start
        the next solve cold (DAQP: from an empty active set, as a new workspace; OSQP keeps
        its last iterates as its warm start but gets ``max_iter_cold``) and zero the
        counters."""
        self._fallbacks.forget()
        self.qp.cold_start()
        self.status_counts = dict.fromkeys(self.status_counts, 0)
        self.fallback_count = 0

    def stored_plan(self):
        """(X, U, x_r,N, u_r,N, w_bar_{N-1}) the next candidate shifts, or None."""
        return self._fallbacks.plan()

    # ------------------------------------------------------------------ conveniences
    def qp_vectors(self, x_t, r, w_mean_seq=None, w1_halfwidths=None, w2_halfwidths=None):
        """(q, l, u, theta) of the QP for the given data, by the readable reference path."""
        data = self._data.parse(x_t, r, w_mean_seq, w1_halfwidths, w2_halfwidths)
        return self.qp.vectors(*data)

    def tightened_sets(self, w1_halfwidths=None, w2_halfwidths=None):
        """(X-bar, U-bar) as Polytopes in original units for the given half-widths (checks)."""
        return self.design.tightened_sets(w1_halfwidths, w2_halfwidths)

    def steady_state(self, r, w_bar=None):
        """(x_r, u_r) with x_r = A x_r + B u_r + E w_bar, C x_r = r."""
        return self.design.steady_state(r, w_bar)

    @property
    def step_data(self) -> StepData:
        """The data d of the last step (read it, do not write: QP replays, tests)."""
        return self._data

    @property
    def qp_size(self):
        """(variables, constraint rows, nnz(P), nnz(A)) of the QP."""
        return self.qp.size
