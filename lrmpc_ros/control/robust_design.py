"""The robust ancillary gain of one DG over its uncertainty box (issue 14).

The box: the true filter has R_f (1 + dR), L_f (1 + dL), C_f (1 + dC) with
|dR| <= ``mpc.dR_rel``, |dL| <= ``mpc.dL_rel``, |dC| <= ``mpc.dC_rel`` (paper section V,
"the upper bound of parametric uncertainties", either sign). Its 8 vertices give the
delay-augmented models (A_i, B_i) of :func:`true_model`.

K is searched by :func:`lrmpc_ros.tube.robust_gain.robust_gain` over dq-symmetric
gains: each of the three 2 x 2 blocks of K (on v, i_f, u(k-1)) is [[a, b], [-b, a]]
(the dq frame rotates; the same law in every direction of the plane), 6 parameters.
The search minimises

    h_{S_K(inf)}(e_vd)  +  i_h (|v / i_o|(6 f_0) + |v / i_o|(12 f_0))

* the support of the tube S_K(inf) of W = E W_1 (+) W_2 (the rmpc design W: W_1 of
  ``rmpc_w1_halfwidth_a``, W_2 bounded by L_2) in v_d: the room the tube takes between
  the reference and X (nominal A_K = A + B K);
* the gain from the load current to the voltage of the nominal closed loop at 6 f_0 and
  12 f_0 (the dq images of the 5th / 7th and the 11th / 13th harmonics, the loads'
  largest), times i_h = ``ancillary_harmonic_current_a``: the voltage that harmonic
  current would leave;

subject to max_i rho(A_i + B_i K) <= ``ancillary_rho_max`` at the 8 vertices, from the
LQR gain of the controller's own (Q, R) (robust at the vertices, but slow: its tube is
several times larger). :func:`robust_ancillary_gain` is cached: every controller of a
process with the same DG and settings shares one search (about 1 s).
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple

import numpy as np

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control import design_table
from lrmpc_ros.model.lc_filter import delay_augmented_model, steady_state_operator
from lrmpc_ros.model.loaded_filter import (
    LOAD_STATES,
    OBSERVED_STATES,
    loaded_delay_augmented_model,
    series_rl_load,
)
from lrmpc_ros.tube import (
    BoxDisturbance,
    finite_horizon_gain,
    lqr,
    lyapunov_terminal_weight,
    spectral_radius,
)
from lrmpc_ros.tube.robust_gain import (
    ROBUST_GAIN_CONSTANTS,
    RobustGain,
    VertexModels,
    evaluate_gain,
    robust_gain,
    tube_support,
    worst_spectral_radius,
)

__all__ = [
    "DESIGN_LOAD_FRACTIONS",
    "DESIGN_LOAD_PF",
    "box_vertices_rel",
    "design_vertices",
    "dq_symmetric_gain",
    "harmonic_gain",
    "plant_models",
    "robust_ancillary_gain",
    "stage_weight_search",
    "true_model",
]


def true_model(nominal: DGParameters, unc: Uncertainty):
    """The delay-augmented model of the true filter (nominal scaled by 1 + d*)."""
    t = unc.apply(nominal)
    return delay_augmented_model(t.R_f, t.L_f, t.C_f, t.omega_0, t.T_s, t.delay)


def box_vertices_rel(box=(0.1, 0.2, 0.1)) -> list[Uncertainty]:
    """The 8 vertices (dR, dL, dC) of the box |dR| <= box[0], |dL| <= box[1], |dC| <= box[2]."""
    return [
        Uncertainty(sR * box[0], sL * box[1], sC * box[2])
        for sR, sL, sC in itertools.product((-1.0, 1.0), repeat=3)
    ]


#: the design loads: series R-L loads of these fractions of the largest design load
#: (``w2_load_current_pu`` of the rating), at these power factors, at every vertex
DESIGN_LOAD_FRACTIONS = (1.0, 1.0 / 3.0, 1.0 / 10.0, 1.0 / 30.0)
DESIGN_LOAD_PF = (0.8, 0.9, 0.99)


def design_vertices(params: DGParameters, box, load_max_pu: float) -> list[VertexModels]:
    """The plants the robust design is checked on: :func:`plant_models` of the 8 vertices
    of the box."""
    return plant_models(params, box_vertices_rel(box), load_max_pu)


def plant_models(params: DGParameters, plants, load_max_pu: float) -> list[VertexModels]:
    """The true plants ``plants`` (Uncertainty) without load, and each with every design
    load (loaded_filter.py; none if load_max_pu <= 0), closed by the law
    u = u_r + K (z - x_r) whose steady state (x_r, u_r) follows the measured i_o:
    u = K (z - G_xw i_o) + G_uw i_o at zero reference."""
    plants = list(plants)
    plain = VertexModels.plain([(m.A, m.B) for m in (true_model(params, u) for u in plants)])
    if load_max_pu <= 0:
        return [plain]
    nominal = delay_augmented_model(
        params.R_f, params.L_f, params.C_f, params.omega_0, params.T_s, params.delay
    )
    _, Gxw, _, Guw = steady_state_operator(nominal)
    select = np.eye(8)[list(OBSERVED_STATES)]
    load = np.eye(8)[list(LOAD_STATES)]
    C = select - Gxw @ load
    D = Guw @ load
    A_s, B_s = [], []
    for u in plants:
        t = u.apply(params)
        for frac in DESIGN_LOAD_FRACTIONS:
            for pf in DESIGN_LOAD_PF:
                S_va = frac * load_max_pu * params.S_base
                R_l, L_l = series_rl_load(S_va, pf, params.V_base, params.omega_0)
                A, B = loaded_delay_augmented_model(
                    t.R_f, t.L_f, t.C_f, t.omega_0, t.T_s, t.delay, R_l, L_l
                )
                A_s.append(A)
                B_s.append(B)
    M = len(A_s)
    loaded = VertexModels(
        np.stack(A_s),
        np.stack(B_s),
        np.broadcast_to(C, (M, *C.shape)),
        np.broadcast_to(D, (M, *D.shape)),
    )
    return [plain, loaded]


def dq_symmetric_gain(theta) -> np.ndarray:
    """K (2, 6) from theta = [a_v, b_v, a_i, b_i, a_u, b_u]: blocks [[a, b], [-b, a]]."""
    theta = np.asarray(theta, dtype=float)
    if theta.shape != (6,):
        raise ValueError(f"theta must have 6 entries, got shape {theta.shape}")
    K = np.empty((2, 6))
    for j in range(3):
        a, b = theta[2 * j], theta[2 * j + 1]
        K[:, 2 * j : 2 * j + 2] = [[a, b], [-b, a]]
    return K


def _theta_of(K) -> np.ndarray:
    """The dq-symmetric part of K: theta with dq_symmetric_gain(theta) closest to K."""
    theta = np.empty(6)
    for j in range(3):
        blk = K[:, 2 * j : 2 * j + 2]
        theta[2 * j] = 0.5 * (blk[0, 0] + blk[1, 1])
        theta[2 * j + 1] = 0.5 * (blk[0, 1] - blk[1, 0])
    return theta


def harmonic_gain(model, K, f_hz: float) -> float:
    """max |v / i_o| (dq, per axis) of the closed loop z+ = (A + B K) z + E i_o at f_hz."""
    z = np.exp(2j * math.pi * f_hz * model.T_s)
    H = np.linalg.solve(z * np.eye(model.n) - (model.A + model.B @ K), model.E)
    return float(np.abs(H[:2, :]).max())


#: the share of the room between the reference and X on v_d that the tube may take:
#: above it the K search is repeated with that room as a constraint (robust_ancillary_gain),
#: and lrmpc-launch warns if it still does not fit (control.robustness.tube_room_warning).
#: Above 1 the reference is outside X (-) S; measured on commissioned models
#: (docs/preview.md section 7): 1.005 and 1.007 failed, 0.90-0.95 ran
TUBE_ROOM_SHARE = 0.93


class DesignArgs(NamedTuple):
    """The arguments of :func:`robust_ancillary_gain` as the caches hold them (hashable,
    floats; :func:`design_args`)."""

    params: DGParameters
    box: tuple
    L2: tuple
    w1_halfwidth: float
    harmonic_a: float
    rho_max: float
    Q: tuple
    R: tuple
    support_limit: float | None
    room_L2: tuple | None


@functools.lru_cache(maxsize=16)
def _design_problem(a: DesignArgs):
    """(problem, extra_cost, room_hw, theta0, key): the search's inputs, and the key of
    the design in the table (control/design_table.py)."""
    params, box, L2, w1_halfwidth, harmonic_a, rho_max, Q, R, support_limit, room_L2 = a
    nominal = delay_augmented_model(
        params.R_f, params.L_f, params.C_f, params.omega_0, params.T_s, params.delay
    )
    vertices = design_vertices(params, box, 0.0)
    w1 = np.full(2, w1_halfwidth)
    G0, hw, _ = BoxDisturbance(w1_halfwidths=w1, L2=np.array(L2)).directions(nominal.E)
    room_hw = None
    if room_L2 is not None:
        room_hw = BoxDisturbance(w1_halfwidths=w1, L2=np.array(room_L2)).directions(nominal.E)[1]
    theta0 = _theta_of(lqr(nominal.A, nominal.B, np.diag(Q), np.diag(R)).K)
    f_h = (6.0 * params.f_0, 12.0 * params.f_0)
    direction = np.eye(nominal.n)[0]

    def extra_cost(K):
        return harmonic_a * sum(harmonic_gain(nominal, K, f) for f in f_h)

    problem = (nominal.A, nominal.B, vertices, G0, hw, direction, dq_symmetric_gain)
    key = design_table.problem_key(
        [nominal.A, nominal.B, nominal.E, G0, hw, direction, theta0]
        + [getattr(v, m) for v in vertices for m in "ABCD"]
        + ([] if room_hw is None else [room_hw]),
        [rho_max, harmonic_a, *f_h, support_limit, *ROBUST_GAIN_CONSTANTS],
        [_design_problem, _cached_design, robust_gain, evaluate_gain, tube_support]
        + [worst_spectral_radius, harmonic_gain, dq_symmetric_gain, _theta_of, spectral_radius],
    )
    return problem, extra_cost, room_hw, theta0, key


@functools.lru_cache(maxsize=16)
def _cached_design(a: DesignArgs):
    """The design of ``a``: stored in the table and still accepted, or searched."""
    problem, extra_cost, room_hw, theta0, key = _design_problem(a)
    params, box, rho_max, support_limit = a.params, a.box, a.rho_max, a.support_limit
    stored = design_table.lookup(key)
    if stored is not None:
        gain = evaluate_gain(*problem, stored, extra_cost, room_hw)
        if gain.worst_rho <= rho_max + 1e-3:  # the search's own acceptance
            return gain
    design_table.check_search_allowed(key)
    search = functools.partial(
        robust_gain, *problem, rho_max=rho_max, extra_cost=extra_cost, room_hw=room_hw
    )
    gain = search(theta0)
    if support_limit is not None and gain.room_support > support_limit:
        # the valley is flat (tubes of 377-419 V at the same cost, docs/preview.md
        # section 7): search again from there with the room as a constraint
        gain = search(gain.theta, support_limit=support_limit)
    design_table.record(
        key,
        gain.theta,
        {
            "filter": [params.R_f, params.L_f, params.C_f],
            "S_base": params.S_base,
            "box": list(box),
            "support_v_d": gain.support,
            "room_support_v_d": gain.room_support,
            "worst_rho": gain.worst_rho,
        },
    )
    return gain


def clear_design_cache() -> None:
    """Forget the designs of this process (each is found again in the table or searched)."""
    _cached_design.cache_clear()
    _design_problem.cache_clear()


def robust_ancillary_gain(
    params: DGParameters,
    box,
    L2,
    w1_halfwidth: float,
    harmonic_current_a: float,
    rho_max: float,
    Q_diag,
    R_diag,
    support_limit: float | None = None,
    room_L2=None,
) -> RobustGain:
    """The robust K of the module docstring for this DG, box (dR, dL, dC), L_2 (6,),
    W_1 half-width [A], harmonic weight [A], rho_max, and the diagonal (Q, R) whose LQR
    gain starts the search. ``support_limit`` [V]: if the tube's v_d support ends above
    it, the search is repeated from there with it as a constraint (the first result is
    kept when it fits, so a design that fits is not changed). ``room_L2`` (6,): the L_2
    of the tube that has to fit, when the search minimises another one (default L2;
    ``RobustGain.room_support`` is its support)."""
    args = (params, box, L2, w1_halfwidth, harmonic_current_a, rho_max, Q_diag, R_diag)
    return _cached_design(design_args(*args, support_limit, room_L2))


def robust_design_key(*args, **kwargs) -> str:
    """The key in the design table (control/design_table.py) of the design that
    :func:`robust_ancillary_gain` gives for the same arguments; nothing is searched."""
    return _design_problem(design_args(*args, **kwargs))[-1]


def design_args(
    params,
    box,
    L2,
    w1_halfwidth,
    harmonic_current_a,
    rho_max,
    Q_diag,
    R_diag,
    support_limit=None,
    room_L2=None,
) -> DesignArgs:
    """:func:`robust_ancillary_gain`'s arguments as a :class:`DesignArgs`."""
    return DesignArgs(
        params,
        tuple(float(b) for b in box),
        tuple(float(v) for v in L2),
        float(w1_halfwidth),
        float(harmonic_current_a),
        float(rho_max),
        tuple(float(v) for v in Q_diag),
        tuple(float(v) for v in R_diag),
        None if support_limit is None else float(support_limit),
        None if room_L2 is None else tuple(float(v) for v in room_L2),
    )


def stage_weight_search(
    params: DGParameters,
    box,
    load_max_pu: float,
    K_tube,
    q_i_grid,
    r_u_grid,
    N: int,
    q_v: float = 1.0,
    q_u_prev: float = 0.0,
) -> list[dict]:
    """The search that chose the stage weights (docs/robustness.md): per (q_i, r_u) of the
    grid, the worst spectral radius over :func:`design_vertices` (the box with and without
    the design loads) of the two laws the nominal plan applies away from constraints:

    * ``mpc``: the nominal MPC's, the LQR gain of (Q, R) (P = DARE);
    * ``tube``: the tube controllers' nominal plan, the horizon-N gain from P = Lyapunov
      of ``K_tube`` (it acts on x~_0 - x_r, so it is what rmpc / lrmpc apply to the part
      of x - x_r that their initial set Omega_0 does not absorb).
    """
    nominal = delay_augmented_model(
        params.R_f, params.L_f, params.C_f, params.omega_0, params.T_s, params.delay
    )
    vertices = design_vertices(params, box, load_max_pu)
    K_tube = np.asarray(K_tube, dtype=float)
    rows = []
    for q_i in q_i_grid:
        for r_u in r_u_grid:
            Q = np.diag([q_v, q_v, q_i, q_i, q_u_prev, q_u_prev])
            R = np.eye(2) * r_u
            K_mpc = lqr(nominal.A, nominal.B, Q, R).K
            P_tube = lyapunov_terminal_weight(nominal.A, nominal.B, K_tube, Q, R)
            K_plan = finite_horizon_gain(nominal.A, nominal.B, Q, R, P_tube, N)
            rows.append(
                {
                    "q_i": float(q_i),
                    "r_u": float(r_u),
                    "mpc": worst_spectral_radius(K_mpc, vertices),
                    "tube": worst_spectral_radius(K_plan, vertices),
                    "mpc_nominal": spectral_radius(nominal.A + nominal.B @ K_mpc),
                }
            )
    return rows
