"""A robustly stabilising ancillary gain K for a polytopic model (eq. (FeedPol), (Ak)).

The true plant is one of a set of models (the vertices of a parameter box, possibly
with dynamic elements the controller does not model, such as a load); the tube is built
with the nominal (A, B). A vertex is a :class:`VertexModels` stack: the closed loop of
the law u = K y + D s on a plant s+ = A_i s + B_i u with y = C_i s (the controller's
state seen from the vertex's state s) is ``A_i + B_i (K C_i + D_i)``; without extra
states C_i = I, D_i = 0 and it is A_i + B_i K. K has to do two things at once:

* keep every vertex's closed loop Schur, with a margin: rho <= rho_max (the error
  e = x - x~ then decays on every plant of the box, not only the nominal one);
* keep the tube small: the support of S_K(inf) = sum_j A_K^j W (A_K = A + B K, W the
  zonotope G0 diag(hw) of eq. (W)) in the direction d that limits the design (the
  voltage row: the room between the reference and X), which is what has to fit X.

A plain LQR gain does not combine the two: LQR weights that make it robust make it
slow, and a slow K has a large S_K(inf) (docs/robustness.md). :func:`robust_gain`
therefore searches K over a parameterisation ``K = structure(theta)`` (few parameters,
e.g. the dq-symmetric blocks of an inverter), minimising

    J(theta) = h_{S_K(inf)}(d) + extra_cost(K) + penalty * max(0, rho_worst - rho_max)^2

by Nelder-Mead (derivative-free: rho_worst is not smooth), plus, with a
``support_limit`` s_max, ``_ROOM_PENALTY * max(0, h - s_max)^2 / s_max`` (the room the
tube has to fit in; the microgrid repeats its search with it when the first result does
not fit, control/robust_design.py). h_{S_K(inf)}(d) is computed
exactly, ``sum_j |d^T A_K^j G0| hw``, until the terms fall below ``support_rel_tol``
of the sum (:func:`tube_support`). The result is deterministic (fixed start, fixed
iteration budget), so the same parameters give the same K in every process.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import minimize

from lrmpc_ros.tube.lqr import spectral_radius
from lrmpc_ros.tube.sets import as_array

__all__ = [
    "RobustGain",
    "VertexModels",
    "evaluate_gain",
    "robust_gain",
    "tube_support",
    "worst_spectral_radius",
]

#: the search stops growing the support sum at this relative size of a term
_SUPPORT_REL_TOL = 1e-9
_SUPPORT_MAX_TERMS = 2000
#: rho_worst above rho_max costs penalty * excess^2 (support units); beyond 1: _DIVERGENT
_PENALTY = 1e7
_DIVERGENT = 1e9
#: support above support_limit costs this * excess^2 / support_limit (in support units,
#: whatever they are): an optimum ends within ~support_limit / 2e5 above the limit
_ROOM_PENALTY = 1e5
#: the search's numeric settings (part of a stored design's key, control/design_table.py)
ROBUST_GAIN_CONSTANTS = (_SUPPORT_REL_TOL, _SUPPORT_MAX_TERMS, _PENALTY, _DIVERGENT, _ROOM_PENALTY)


def tube_support(A_K, G0, hw, direction, rel_tol: float = _SUPPORT_REL_TOL) -> float:
    """h_{S_K(inf)}(d) = sum_{j >= 0} |d^T A_K^j G0| hw for Schur A_K (inf if not Schur)."""
    A_K = as_array(A_K, "A_K", (None, None))
    n = A_K.shape[0]
    G0 = as_array(G0, "G0", (n, None))
    hw = as_array(hw, "hw", (G0.shape[1],))
    row = as_array(direction, "direction", (n,)).copy()
    if spectral_radius(A_K) >= 1.0:
        return np.inf
    total = 0.0
    for _ in range(_SUPPORT_MAX_TERMS):
        term = float(np.abs(row @ G0) @ hw)
        total += term
        if term <= rel_tol * total or not np.any(row):
            return total
        row = row @ A_K
    return total


@dataclass(frozen=True, eq=False)
class VertexModels:
    """M vertex plants of one state dimension s, stacked: A (M, s, s), B (M, s, m),
    C (M, n, s) (the controller's state y = C s), D (M, m, s) (a fixed part of the law,
    e.g. a feed-forward); closed loop A + B (K C + D) (module docstring)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @classmethod
    def plain(cls, models: Sequence[tuple[np.ndarray, np.ndarray]]) -> VertexModels:
        """Plants (A_i, B_i) whose state the controller measures: C = I, D = 0."""
        A = np.stack([np.asarray(a, dtype=float) for a, _ in models])
        B = np.stack([np.asarray(b, dtype=float) for _, b in models])
        M, s, m = B.shape
        return cls(A, B, np.broadcast_to(np.eye(s), (M, s, s)), np.zeros((M, m, s)))

    def __post_init__(self) -> None:
        M, s = self.A.shape[0], self.A.shape[1]
        m, n = self.B.shape[2], self.C.shape[1]
        for name, shape in (("A", (M, s, s)), ("B", (M, s, m)), ("C", (M, n, s)), ("D", (M, m, s))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"VertexModels.{name} must have shape {shape}")

    def closed_loops(self, K) -> np.ndarray:
        """(M, s, s): A_i + B_i (K C_i + D_i)."""
        return self.A + self.B @ (K[None] @ self.C + self.D)


def worst_spectral_radius(K, vertices: Sequence[VertexModels]) -> float:
    """The largest spectral radius of the closed loops of every vertex stack."""
    return max(float(np.abs(np.linalg.eigvals(v.closed_loops(K))).max()) for v in vertices)


@dataclass(frozen=True)
class RobustGain:
    """The designed K (m, n), its parameters theta, and what the design states.

    nominal_rho: rho(A + B K); worst_rho: max over the vertices; support: h_{S_K(inf)}(d);
    room_support: the same for the half-widths ``room_hw`` of the room constraint (= support
    without them); extra: extra_cost(K); evaluations: objective calls; seconds: wall time
    of the search.
    """

    K: np.ndarray
    theta: np.ndarray
    nominal_rho: float
    worst_rho: float
    support: float
    room_support: float
    extra: float
    evaluations: int
    seconds: float


def robust_gain(
    A,
    B,
    vertices: Sequence[VertexModels],
    G0,
    hw,
    direction,
    structure: Callable[[np.ndarray], np.ndarray],
    theta0,
    rho_max: float,
    extra_cost: Callable[[np.ndarray], float] | None = None,
    max_evaluations: int = 4000,
    max_restarts: int = 10,
    support_limit: float | None = None,
    room_hw=None,
) -> RobustGain:
    """K = structure(theta) minimising the tube support under rho_worst <= rho_max (module
    docstring), from theta0. ``support_limit``: a support above it costs
    ``_ROOM_PENALTY * excess^2 / support_limit`` as well (the room the tube has to fit
    in); ``room_hw``: the half-widths (on the same G0) of the tube that has to fit, when
    it is not the one minimised (default: hw). Raises ValueError if the search ends
    outside rho_max."""
    if support_limit is not None and not (math.isfinite(support_limit) and support_limit > 0):
        raise ValueError(f"support_limit must be finite and > 0, got {support_limit!r}")
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    theta0 = as_array(theta0, "theta0", (None,))
    if not 0.0 < rho_max < 1.0:
        raise ValueError(f"rho_max must be in (0, 1), got {rho_max!r}")
    if not vertices:
        raise ValueError("vertices must list at least one VertexModels stack")
    for i, v in enumerate(vertices):
        if v.C.shape[1] != n or v.B.shape[2] != B.shape[1]:
            raise ValueError(f"vertices[{i}] must act on {n} states and {B.shape[1]} inputs")
    extra_cost = extra_cost or (lambda K: 0.0)
    hw = as_array(hw, "hw", (None,))
    room_hw = hw if room_hw is None else as_array(room_hw, "room_hw", hw.shape)

    def cost(theta):
        K = structure(theta)
        worst = worst_spectral_radius(K, vertices)
        if worst >= 1.0:
            return _DIVERGENT * worst
        excess = max(0.0, worst - rho_max)
        A_K = A + B @ K
        support = tube_support(A_K, G0, hw, direction)
        room = 0.0
        if support_limit is not None:
            fitted = support if room_hw is hw else tube_support(A_K, G0, room_hw, direction)
            if fitted > support_limit:
                room = _ROOM_PENALTY * (fitted - support_limit) ** 2 / support_limit
        return support + extra_cost(K) + _PENALTY * excess**2 + room

    t0 = time.perf_counter()
    theta, best, evaluations = theta0, cost(theta0), 1
    for _ in range(max_restarts + 1):  # a restart rebuilds the simplex: escapes a stall
        res = minimize(
            cost,
            theta,
            method="Nelder-Mead",
            options={"maxfev": int(max_evaluations), "xatol": 1e-7, "fatol": 1e-4},
        )
        evaluations += int(res.nfev)
        improved = res.fun < best - 1e-6 * abs(best)
        if res.fun < best:
            theta, best = res.x, float(res.fun)
        if not improved:
            break
    gain = evaluate_gain(A, B, vertices, G0, hw, direction, structure, theta, extra_cost, room_hw)
    if gain.worst_rho > rho_max + 1e-3:
        raise ValueError(
            f"robust_gain: no K with worst-vertex spectral radius <= rho_max = {rho_max:g} "
            f"found from theta0 (best {gain.worst_rho:.4f})"
        )
    return replace(gain, evaluations=evaluations, seconds=time.perf_counter() - t0)


def evaluate_gain(
    A, B, vertices, G0, hw, direction, structure, theta, extra_cost=None, room_hw=None
) -> RobustGain:
    """The :class:`RobustGain` of K = structure(theta), without a search (a theta found
    before, e.g. control/design_table.py): what :func:`robust_gain` states of its result
    (0 evaluations, 0 s)."""
    K = structure(theta)
    A_K = A + B @ K
    support = tube_support(A_K, G0, hw, direction)
    same_tube = room_hw is None or room_hw is hw  # robust_gain passes hw itself by default
    return RobustGain(
        K=K,
        theta=np.asarray(theta, dtype=float),
        nominal_rho=spectral_radius(A_K),
        worst_rho=worst_spectral_radius(K, vertices),
        support=support,
        room_support=support if same_tube else tube_support(A_K, G0, room_hw, direction),
        extra=float(extra_cost(K)) if extra_cost is not None else 0.0,
        evaluations=0,
        seconds=0.0,
    )
