"""Robustness of the controllers' linear laws over the parametric uncertainty box.

The true filter has R_f (1 + dR), L_f (1 + dL), C_f (1 + dC) (paper section V, "the upper
bound of parametric uncertainties" |dR| <= 0.1, |dL| <= 0.2, |dC| <= 0.1, either sign);
the controllers use the nominal delay-augmented model z = [v, i_f, u(k-1)]. Away from
the constraints each controller is a linear law, and its closed loop with a true plant
(A_t, B_t) is linear:

* rmpc / lrmpc: the ancillary gain K (with x~_0 free in S the tube MPC applies
  u ~ u_r + K (x - x_r) while x - x_r is inside S, docs/robustness.md), closed loop
  A_t + B_t K;
* mpc: its implicit gain, the first-stage gain of the unconstrained horizon-N problem
  from the terminal weight P (Riccati recursion), closed loop A_t + B_t K_N;
* pi: the cascaded PI with its one-step predictor and four integrators, a linear map
  of (z, integrators), probed from the controller itself (:func:`pi_closed_loop`).

:func:`closed_loop_matrix` gives that matrix, :func:`spectral_radius_at` its spectral
radius for a true plant; a radius >= 1 means the loop diverges on that plant (the
reference integrator of the tube controllers is left out: its gain is small).
:func:`loaded_spectral_radius_at` closes the same law on the plant carrying the design
R-L loads (the load's own feedback through the voltage and the feed-forward of i_o).
"""

from __future__ import annotations

import math

import numpy as np

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.control.pi import PIController
from lrmpc_ros.control.robust_design import TUBE_ROOM_SHARE, plant_models, true_model
from lrmpc_ros.control.tube_controller import (
    MODEL_FILTER_FIELDS,
    MicrogridTubeController,
    TubeControllerConfig,
    voltage_room,
)
from lrmpc_ros.tube.lqr import finite_horizon_gain
from lrmpc_ros.tube.robust_gain import worst_spectral_radius

__all__ = [
    "closed_loop_matrix",
    "design_box_warning",
    "tube_room_warning",
    "linear_gain",
    "loaded_spectral_radius_at",
    "pi_closed_loop",
    "spectral_radius_at",
]


def design_box_warning(unc: Uncertainty, cfg: TubeControllerConfig) -> str | None:
    """A warning naming the design box if the true plant ``unc`` lies outside it, else None.

    The box is the controllers' |dR| <= mpc.dR_rel, |dL| <= mpc.dL_rel, |dC| <= mpc.dC_rel
    (the one W_2 is computed for, docs/robustness.md); a plant outside it is run all the
    same, without the guarantees the design claims.
    """
    box = (cfg.dR_rel, cfg.dL_rel, cfg.dC_rel)
    model = [getattr(cfg, name) for name in MODEL_FILTER_FIELDS]
    plant = (unc.dR_rel, unc.dL_rel, unc.dC_rel)
    # the box is around the model's filter (mpc.model_d*_rel): the plant relative to it
    got = [(1 + p) / (1 + m) - 1 for p, m in zip(plant, model, strict=True)]
    if all(abs(g) <= b + 1e-12 for g, b in zip(got, box, strict=True)):
        return None
    against = " against its model's filter" if any(model) else ""
    return (
        f"plant dR/dL/dC = {got[0]:+.3g}/{got[1]:+.3g}/{got[2]:+.3g}{against} lies outside "
        f"the design box |dR| <= {box[0]:g}, |dL| <= {box[1]:g}, |dC| <= {box[2]:g} "
        "(mpc.dR_rel, mpc.dL_rel, mpc.dC_rel): no robustness guarantee"
    )


def tube_room_warning(gain, p: DGParameters, cfg: TubeControllerConfig) -> str | None:
    """A warning if the tube of rmpc's design W under the ancillary ``gain``
    (:class:`~lrmpc_ros.tube.robust_gain.RobustGain`, None: no tube, mpc) takes more than
    ``TUBE_ROOM_SHARE`` (control.robust_design) of the room between the voltage
    reference and X on v_d (h_S(e_vd) against :func:`voltage_room`), else None. The K
    search already retries with that room as a constraint; this names a design where
    that did not suffice."""
    if gain is None:
        return None
    room = voltage_room(p, cfg)
    support = float(gain.room_support)
    # the retried search ends on the limit to within its soft penalty (~0.01 V)
    if room > 0 and support <= TUBE_ROOM_SHARE * room + 0.5:
        return None
    share = support / room if room > 0 else math.inf
    effect = (
        "the reference is outside X (-) S: the QP fails near it"
        if share > 1
        else "little room is left for load steps"
    )
    return (
        f"the tube takes {support:.0f} V of the {room:.0f} V between the reference and X on "
        f"v_d ({share:.1%} > {TUBE_ROOM_SHARE:.0%}): {effect}; raise mpc.v_max_pu or keep "
        "the model nearer the nominal filter"
    )


def pi_closed_loop(ctrl: PIController, A_t, B_t) -> np.ndarray:
    """Closed loop of the PI controller with the true plant (A_t, B_t), zero load and
    reference (a linear map of s = [z; int_v; int_i], 10 states), without saturation.

    Probed column by column: the controller's state is set to s, one make_step is taken
    and the plant advanced by one period; PI without saturation is linear in s.
    """
    n = A_t.shape[0] + 4
    M = np.zeros((n, n))
    for j in range(n):
        s = np.zeros(n)
        s[j] = 1.0
        ctrl.reset()
        z = s[:6]
        ctrl._u_prev = z[4:].copy()
        ctrl._int_v = s[6:8].copy()
        ctrl._int_i = s[8:10].copy()
        out = ctrl.make_step(ControllerInput(0, 0.0, z[:4], np.zeros(2), np.zeros(2)))
        z1 = A_t @ z + B_t @ out.u
        M[:, j] = np.concatenate([z1, ctrl._int_v, ctrl._int_i])
    ctrl.reset()
    return M


def closed_loop_matrix(ctrl, A_t, B_t) -> np.ndarray:
    """The linear closed loop of ``ctrl`` (pi, mpc, rmpc, lrmpc) with the true (A_t, B_t)."""
    if isinstance(ctrl, PIController):
        return pi_closed_loop(ctrl, A_t, B_t)
    if not isinstance(ctrl, MicrogridTubeController):
        raise ValueError(f"no linear law known for {type(ctrl).__name__}")
    return A_t + B_t @ linear_gain(ctrl)


def spectral_radius_at(ctrl, nominal: DGParameters, unc: Uncertainty) -> float:
    """rho of the closed loop of ``ctrl`` with the true plant ``unc`` (>= 1: divergent)."""
    m = true_model(nominal, unc)
    M = closed_loop_matrix(ctrl, m.A, m.B)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def linear_gain(ctrl) -> np.ndarray:
    """The state-feedback gain of a tube controller's linear law (mpc: its implicit
    horizon-N gain; rmpc / lrmpc: the ancillary K)."""
    if not isinstance(ctrl, MicrogridTubeController):
        raise ValueError(f"no state-feedback gain known for {type(ctrl).__name__}")
    ds = ctrl.mpc.design
    if ctrl.name == "mpc":
        return finite_horizon_gain(ds.A, ds.B, ds.Q, ds.R, ds.P, ds.N)
    return ds.K


def loaded_spectral_radius_at(ctrl, nominal: DGParameters, unc: Uncertainty, load_max_pu) -> float:
    """The largest rho of the loop of a tube controller's linear law with the true plant
    ``unc`` carrying each design load up to ``load_max_pu`` (control/robust_design.py)."""
    K = linear_gain(ctrl)
    return worst_spectral_radius(K, plant_models(nominal, [unc], load_max_pu))
