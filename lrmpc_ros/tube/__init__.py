"""Generic tube-based robust MPC (no ROS, nothing microgrid-specific).

For a discrete LTI model ``x+ = A x + B u + E w_1 + w_2`` with box or polytope
constraints and a box disturbance description (``W = E W_1 (+) W_2``):

* :func:`lqr` - ancillary gain K (u = u~ + K (x - x~), eq. (FeedPol)) and P (DARE).
* :class:`BoxDisturbance`, :func:`parametric_bound` - W and the bound L_2 on w_2.
* :class:`ParametricMRPI` - RPI outer approximation of S_K(inf) (eq. (W), (hatW)) whose
  support function is linear in the box half-widths (LRMPC re-tightening = one mat-vec).
* :class:`ScaledTerminalSet`, :func:`steady_state_operator` - X_f and (x_r, u_r), Lemma 1.
* :class:`TubeMPC` - eq. (OptimFinal) on OSQP, fallbacks of Theorem 1; ``tube=False``
  gives the plain nominal MPC.
* :mod:`sets` - Box, Polytope, Zonotope, support functions, Minkowski/Pontryagin.

See docs/tube.md for the derivations and the guarantees.
"""

from lrmpc_ros.tube.disturbance import (
    BoxDisturbance,
    box_vertices,
    parametric_bound,
    parametric_bound_polytope,
)
from lrmpc_ros.tube.lqr import (
    LQRResult,
    check_schur,
    lqr,
    lyapunov_terminal_weight,
    spectral_radius,
)
from lrmpc_ros.tube.mrpi import MRPIReport, ParametricMRPI
from lrmpc_ros.tube.sets import Box, Polytope, Zonotope, minkowski_sum, pontryagin_difference
from lrmpc_ros.tube.terminal import ScaledTerminalSet, maximal_invariant_set, steady_state_operator
from lrmpc_ros.tube.tube_mpc import (
    Constraints,
    LTIModel,
    StepResult,
    StepStatus,
    TubeMPC,
    TubeMPCOptions,
)

__all__ = [
    "Box",
    "BoxDisturbance",
    "Constraints",
    "LQRResult",
    "LTIModel",
    "MRPIReport",
    "ParametricMRPI",
    "Polytope",
    "ScaledTerminalSet",
    "StepResult",
    "StepStatus",
    "TubeMPC",
    "TubeMPCOptions",
    "Zonotope",
    "box_vertices",
    "check_schur",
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
