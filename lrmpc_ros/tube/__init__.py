"""Generic tube-based robust MPC (no ROS, nothing microgrid-specific).

For a discrete LTI model ``x+ = A x + B u + E w_1 + w_2`` with box or polytope
constraints and a box description of the disturbance (``W = E W_1 (+) W_2``). One
concept per module, bottom to top:

* :mod:`.sets` - Box, Polytope, Zonotope, support functions, Minkowski / Pontryagin.
* :mod:`.lqr` - ancillary gain K (u = u~ + K (x - x~), eq. (FeedPol)), P (DARE), Schur,
  the finite-horizon gain of a nominal MPC.
* :mod:`.robust_gain` - :func:`robust_gain`, a structured K robustly stabilising a set of
  vertex models with the smallest tube support (:func:`tube_support`).
* :mod:`.disturbance` - :class:`BoxDisturbance` (W), :func:`parametric_bound` (L_2) and
  :class:`MembershipTest` (w in W, one mat-vec).
* :mod:`.mrpi` - :class:`ParametricMRPI`, the tube S: an RPI outer approximation of
  S_K(inf) (eq. (W), (hatW)) whose support is linear in the box half-widths.
* :mod:`.terminal` - :func:`steady_state_operator` and :class:`ScaledTerminalSet`
  (X_f = theta O, Lemma 1).
* :mod:`.tightening` - :class:`Tightening`, X (-) S and U (-) K S (eq. (constraints)) as
  affine maps of the half-widths.
* :mod:`.options` - :class:`TubeMPCOptions`.
* :mod:`.design` - :class:`TubeDesign`, the frozen design (scaling, K, P, S, tightening,
  Omega_0, X_f, steady-state maps) built from (model, constraints, W, N, Q, R);
  :class:`LTIModel`, :class:`Constraints`.
* :mod:`.step_data` - :class:`StepData`, the data d = [x_t; r; w_bar; w1_halfwidths; L2].
* :mod:`.osqp_solver` - :class:`OSQPSolver`, OSQP set-up, call and acceptance.
* :mod:`.qp` - :class:`TubeQP`, eq. (OptimFinal) as a sparse QP re-tightened by one
  mat-vec per step (y = y0 + M_y d), forced failures; :class:`QPSolution`.
* :mod:`.fallback` - :class:`Fallbacks`, Theorem 1's candidate (eq. (nextsol)) and the
  saturated ancillary law.
* :mod:`.tube_mpc` - :class:`TubeMPC` (Algorithm 1), :class:`StepResult`,
  :class:`StepStatus`; ``tube=False`` gives the plain nominal MPC.

See docs/tube.md for the derivations and the guarantees.
"""

from lrmpc_ros.tube.design import Constraints, LTIModel, TubeDesign
from lrmpc_ros.tube.disturbance import (
    BoxDisturbance,
    MembershipTest,
    box_vertices,
    parametric_bound,
    parametric_bound_polytope,
)
from lrmpc_ros.tube.lqr import (
    LQRResult,
    check_schur,
    finite_horizon_gain,
    lqr,
    lyapunov_terminal_weight,
    spectral_radius,
)
from lrmpc_ros.tube.mrpi import MRPIReport, ParametricMRPI
from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.sets import Box, Polytope, Zonotope, minkowski_sum, pontryagin_difference
from lrmpc_ros.tube.terminal import ScaledTerminalSet, maximal_invariant_set, steady_state_operator
from lrmpc_ros.tube.tube_mpc import StepResult, StepStatus, TubeMPC

__all__ = [
    "Box",
    "BoxDisturbance",
    "Constraints",
    "LQRResult",
    "LTIModel",
    "MRPIReport",
    "MembershipTest",
    "ParametricMRPI",
    "Polytope",
    "ScaledTerminalSet",
    "StepResult",
    "StepStatus",
    "TubeDesign",
    "TubeMPC",
    "TubeMPCOptions",
    "Zonotope",
    "box_vertices",
    "check_schur",
    "finite_horizon_gain",
    "lqr",
    "lyapunov_terminal_weight",
    "maximal_invariant_set",
    "minkowski_sum",
    "parametric_bound",
    "parametric_bound_polytope",
    "pontryagin_difference",
    "spectral_radius",
    "steady_state_operator",
]
