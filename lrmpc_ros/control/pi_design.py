"""The PI baseline's linear law, its closed loops over the uncertainty box, and its design.

Away from saturation and after its first sample, :class:`~lrmpc_ros.control.pi.PIController`
at zero reference is a linear system with state c = [int_v, int_i, i_ff] (the two
integrators and the low-passed load current) and input y = [x, i_o, u(k-1)]:

    x^  = A_x x + A_u u(k-1) + E_x i_o               (one-step prediction, nominal model)
    i_ff' = a i_ff + (1 - a) i_o                     (a = exp(-2 pi f_ff T_s))
    i_f* = i_ff' + omega C_f J v^ - k_pv v^ + int_v
    u    = k_v v^ + omega L_f J i^ + k_pi (i_f* - i^) + int_i - R_ad (i^ - i_o)
    int_v' = int_v - k_iv T_s v,   int_i' = int_i + k_ii T_s (i_f* - i^)

so c' = A_c c + B_c y, u = C_c c + D_c y (:func:`pi_law`, written out from the gains, not
probed). Closed with a true plant of the box (lrmpc_ros.model):

* :func:`unloaded_closed_loop`: z = [x, u(k-1)] (i_o = 0), 12 states;
* :func:`loaded_closed_loop`: a series R-L load as two more states
  (model/loaded_filter.py; y is then the plant's state s itself), 14 states: the load's
  own feedback through v, the prediction's E_x i_o and the feed-forward i_ff;
* :func:`network_closed_loop`: the DG behind its line into a capacitive bus (series
  R-L line, then a shunt capacitor), 16 states. N equal DGs on one bus have this as their
  common mode (each sees its line and 1 / N of the bus capacitor): PI gains that diverged
  on two-dg-droop did so at the frequency this loop's unstable mode predicts;
* :func:`harmonic_impedance`: |v / i_h| of a rotating current i_h = e^{2 pi f J t} i_h(0)
  drawn at the capacitor (on top of the R-L load), integrated exactly over each period
  as the plant does (a zero-order-held i_h misses the phase the feed-forward has to match
  and was 6 times off the simulated harmonic voltage).

:func:`design_search` chose the shipped PIConfig (docs/robustness.md, "The PI baseline"):
a differential evolution over (f_ci, f_cv / f_ci, ratio_i, ratio_v, R_ad, f_ff, k_v),
minimising the worst harmonic impedance at 6 f_0 (the dq image of the 5th / 7th
harmonics, both rotation senses) over the nominal plant and the 8 vertices, without load
and with the largest design load, subject to a spectral radius <= rho_max at the nominal
plant and every vertex without load, with every design load
(robust_design.DESIGN_LOAD_FRACTIONS x DESIGN_LOAD_PF) and behind every design network
(:data:`DESIGN_NETWORKS`); a point that misses rho_max costs 10 + 100 (rho - rho_max),
so when none meets it the search returns the one of least worst radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import differential_evolution

from lrmpc_ros.common.dg import DGParameters, Uncertainty
from lrmpc_ros.control.pi import PIConfig, PIController
from lrmpc_ros.control.robust_design import (
    DESIGN_LOAD_FRACTIONS,
    DESIGN_LOAD_PF,
    box_vertices_rel,
    true_model,
)
from lrmpc_ros.model.lc_filter import continuous_matrices, discretise_zoh
from lrmpc_ros.model.loaded_filter import loaded_delay_augmented_model, series_rl_load

__all__ = [
    "DESIGN_BOUNDS",
    "PIDesignPoint",
    "PILaw",
    "box_plants",
    "DESIGN_NETWORKS",
    "BoxRadii",
    "box_spectral_radii",
    "design_search",
    "evaluate_design",
    "harmonic_impedance",
    "loaded_closed_loop",
    "network_closed_loop",
    "network_plant",
    "pi_law",
    "unloaded_closed_loop",
]

_J = np.array([[0.0, -1.0], [1.0, 0.0]])
#: the search box of :func:`design_search`: (f_ci [Hz], f_cv / f_ci, ratio_i, ratio_v,
#: R_ad [ohm], f_ff [Hz], k_v); integral corners at least an octave below the crossover and
#: the voltage loop at least an octave below the current loop (a textbook cascade)
DESIGN_BOUNDS = ((150.0, 1500.0), (0.05, 0.5), (2.0, 40.0), (2.0, 40.0), (-0.6, 0.3),
                 (0.0, 1500.0), (0.0, 1.0))  # fmt: skip
#: the design networks: (R, X) of the line [ohm, 13.8 kV side, as in the scenarios'
#: ``side: hv``] and the bus shunt per DG [var]: the shortest and the longest line of the
#: shipped networks' range, and 1 / N of their 10 to 20 kvar bus shunts for N = 2 .. 8
DESIGN_NETWORKS = tuple(
    (R, X, Q) for R, X in ((0.25, 0.9), (0.5, 1.6)) for Q in (2.5e3, 5.0e3)
)  # fmt: skip


@dataclass(frozen=True)
class PILaw:
    """c' = A_c c + B_c y, u = C_c c + D_c y (module docstring); c (6), y (8)."""

    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray


def pi_law(ctrl: PIController) -> PILaw:
    """The linear law of ``ctrl`` (module docstring), from its gains and predictor."""
    p, c = ctrl.params, ctrl.config
    w, a, T = p.omega_0, ctrl.ff_pole, p.T_s
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    S_x = np.hstack([ctrl._Ax, ctrl._E, ctrl._Au])  # y -> x^ (4, 8)
    S_v, S_i = S_x[:2], S_x[2:]
    P_v = np.hstack([I2, np.zeros((2, 6))])  # y -> measured v
    P_o = np.hstack([np.zeros((2, 4)), I2, Z2])  # y -> i_o
    # i_f* = R_c c + R_y y and e_i = i_f* - i^ = R_c c + (R_y - S_i) y
    R_c = np.hstack([I2, Z2, a * I2])
    R_y = (w * p.C_f * _J - ctrl.kp_v * I2) @ S_v + (1.0 - a) * P_o
    E_y = R_y - S_i
    C_c = ctrl.kp_i * R_c + np.hstack([Z2, I2, Z2])
    D_c = (
        c.voltage_feedforward_gain * S_v
        + w * p.L_f * _J @ S_i
        + ctrl.kp_i * E_y
        - c.active_damping_ohm * (S_i - P_o)
    )
    A_c = np.vstack(
        [
            np.hstack([I2, Z2, Z2]),
            np.hstack([Z2, I2, Z2]) + ctrl.ki_i * T * R_c,
            np.hstack([Z2, Z2, a * I2]),
        ]
    )
    B_c = np.vstack([-ctrl.ki_v * T * P_v, ctrl.ki_i * T * E_y, (1.0 - a) * P_o])
    return PILaw(A_c, B_c, C_c, D_c)


def _close(law: PILaw, A, B, Y) -> np.ndarray:
    """[plant; c] closed loop with y = Y s."""
    n = A.shape[0]
    M = np.zeros((n + 6, n + 6))
    M[:n, :n] = A + B @ law.D_c @ Y
    M[:n, n:] = B @ law.C_c
    M[n:, :n] = law.B_c @ Y
    M[n:, n:] = law.A_c
    return M


def unloaded_closed_loop(law: PILaw, A_t, B_t) -> np.ndarray:
    """(12, 12) closed loop of [z; c] with the delay-augmented true plant (A_t, B_t), i_o = 0."""
    Y = np.zeros((8, 6))
    Y[:4, :4] = np.eye(4)
    Y[6:, 4:] = np.eye(2)
    return _close(law, np.asarray(A_t), np.asarray(B_t), Y)


def loaded_closed_loop(law: PILaw, A_s, B_s) -> np.ndarray:
    """(14, 14) closed loop of [s; c] with a loaded plant s = [v, i_f, i_o, u(k-1)]
    (:func:`~lrmpc_ros.model.loaded_filter.loaded_delay_augmented_model`)."""
    return _close(law, np.asarray(A_s), np.asarray(B_s), np.eye(8))


def box_plants(box=(0.1, 0.2, 0.1)) -> list[Uncertainty]:
    """The nominal plant and the 8 vertices of the box."""
    return [Uncertainty(0.0, 0.0, 0.0)] + box_vertices_rel(box)


def _design_loads(params: DGParameters, load_max_pu: float) -> list[tuple[float, float]]:
    return [
        series_rl_load(frac * load_max_pu * params.S_base, pf, params.V_base, params.omega_0)
        for frac in DESIGN_LOAD_FRACTIONS
        for pf in DESIGN_LOAD_PF
    ]


def _rho(M) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def network_plant(true: DGParameters, R_line: float, L_line: float, C_bus: float):
    """(A (10, 10), B (10, 2), Y (8, 10)): the true filter ``true`` behind a series R-L line
    [ohm, H, 600 V side] into a shunt capacitor C_bus [F], exact ZOH with the delay; state
    s = [v, i_f, i_line, v_bus, u(k-1)], controller input y = Y s = [v, i_f, i_line, u(k-1)]
    (the DG's output current is the line current)."""
    for name, v in (("R_line", R_line), ("L_line", L_line), ("C_bus", C_bus)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    A_f, B_f, E_f = continuous_matrices(true.R_f, true.L_f, true.C_f, true.omega_0)
    w = true.omega_0
    A_c = np.zeros((8, 8))
    B_c = np.zeros((8, 2))
    A_c[:4, :4], B_c[:4], A_c[:4, 4:6] = A_f, B_f, E_f
    A_c[4:6, :2] = np.eye(2) / L_line
    A_c[4:6, 4:6] = -R_line / L_line * np.eye(2) + w * _J.T
    A_c[4:6, 6:] = -np.eye(2) / L_line
    A_c[6:, 4:6] = np.eye(2) / C_bus
    A_c[6:, 6:] = w * _J.T
    Phi, _ = discretise_zoh(A_c, B_c, true.T_s)
    _, G_delay = discretise_zoh(A_c, B_c, true.delay)
    Phi_rest, G_rest = discretise_zoh(A_c, B_c, true.T_s - true.delay)
    A = np.zeros((10, 10))
    A[:8, :8], A[:8, 8:] = Phi, Phi_rest @ G_delay
    B = np.zeros((10, 2))
    B[:8], B[8:] = G_rest, np.eye(2)
    Y = np.zeros((8, 10))
    Y[:6, :6], Y[6:, 8:] = np.eye(6), np.eye(2)
    return A, B, Y


def network_closed_loop(law: PILaw, A_n, B_n, Y_n) -> np.ndarray:
    """(16, 16) closed loop of [s; c] with :func:`network_plant`'s (A, B, Y)."""
    return _close(law, np.asarray(A_n), np.asarray(B_n), np.asarray(Y_n))


def _design_networks(params: DGParameters):
    """(R_line, L_line, C_bus) on the 600 V side of :data:`DESIGN_NETWORKS`."""
    k2 = params.transformer_ratio**2
    return [
        (R * k2, X * k2 / params.omega_0, Q / (params.omega_0 * params.V_base**2))
        for R, X, Q in DESIGN_NETWORKS
    ]


@dataclass(frozen=True)
class BoxRadii:
    """Spectral radii of the PI loop with one true plant (>= 1: divergent)."""

    plant: Uncertainty
    unloaded: float
    loaded: float  # worst over the design loads
    network: float  # worst over the design networks


def box_spectral_radii(ctrl: PIController, plants, load_max_pu: float = 0.35) -> list[BoxRadii]:
    """Per true plant (Uncertainty): rho without load, the worst with the design loads up
    to ``load_max_pu`` of the rating, the worst behind the design networks."""
    if not (math.isfinite(load_max_pu) and load_max_pu > 0):
        raise ValueError(f"load_max_pu must be finite and > 0, got {load_max_pu!r}")
    law, p = pi_law(ctrl), ctrl.params
    loads = _design_loads(p, load_max_pu)
    networks = _design_networks(p)
    out = []
    for unc in plants:
        m = true_model(p, unc)
        t = unc.apply(p)
        loaded = max(
            _rho(
                loaded_closed_loop(
                    law,
                    *loaded_delay_augmented_model(
                        t.R_f, t.L_f, t.C_f, t.omega_0, t.T_s, t.delay, R_l, L_l
                    ),
                )
            )
            for R_l, L_l in loads
        )
        network = max(_rho(network_closed_loop(law, *network_plant(t, *n))) for n in networks)
        out.append(BoxRadii(unc, _rho(unloaded_closed_loop(law, m.A, m.B)), loaded, network))
    return out


def _injection_plant(true: DGParameters, load, f_hz: float):
    """(A (8, 8), B (8, 2), G (8, 2)): s(k+1) = A s + B u(k) + G i_h(k) with s = [v, i_f,
    i_o, u(k-1)] (i_o the R-L load current; zero rows without load) and i_h rotating at
    f_hz, exact over the period."""
    A_f, B_f, E_f = continuous_matrices(true.R_f, true.L_f, true.C_f, true.omega_0)
    A_c = np.zeros((8, 8))  # [v, i_f, i_load, i_h]
    B_c = np.zeros((8, 2))
    A_c[:4, :4], B_c[:4] = A_f, B_f
    if load is not None:
        R_l, L_l = load
        A_c[:4, 4:6] = E_f
        A_c[4:6, :2] = np.eye(2) / L_l
        A_c[4:6, 4:6] = -R_l / L_l * np.eye(2) + true.omega_0 * _J.T
    A_c[:4, 6:] = E_f
    A_c[6:, 6:] = 2.0 * math.pi * f_hz * _J
    Phi, _ = discretise_zoh(A_c, B_c, true.T_s)
    _, G_delay = discretise_zoh(A_c, B_c, true.delay)
    Phi_rest, G_rest = discretise_zoh(A_c, B_c, true.T_s - true.delay)
    A = np.zeros((8, 8))
    A[:6, :6] = Phi[:6, :6]
    A[:6, 6:] = (Phi_rest @ G_delay)[:6]
    B = np.zeros((8, 2))
    B[:6], B[6:] = G_rest[:6], np.eye(2)
    G = np.zeros((8, 2))
    G[:6] = Phi[:6, 6:]
    return A, B, G


def harmonic_impedance(law: PILaw, true: DGParameters, load, f_hz: float) -> float:
    """|v / i_h| [ohm] in steady state for the current i_h rotating at f_hz (dq; negative:
    the other sense) drawn at the capacitor of the true filter ``true``, with the series
    R-L ``load`` = (R_l, L_l) or None; the controller measures i_o = i_load + i_h."""
    if not math.isfinite(f_hz) or f_hz == 0:
        raise ValueError(f"f_hz must be finite and nonzero, got {f_hz!r}")
    A, B, G = _injection_plant(true, load, f_hz)
    M = loaded_closed_loop(law, A, B)
    N = np.zeros((14, 2))
    N[:8] = G + B @ law.D_c[:, 4:6]
    N[8:] = law.B_c[:, 4:6]
    lam = np.exp(2j * math.pi * f_hz * true.T_s)
    w0 = np.array([1.0, -1.0j])  # e^{f J t} w0 = e^{j 2 pi f t} w0: one rotation sense
    s = np.linalg.solve(lam * np.eye(14) - M, N @ w0)
    return float(abs(s[0]))


@dataclass(frozen=True)
class PIDesignPoint:
    config: PIConfig
    rho_unloaded: float  # worst over the nominal plant and the vertices
    rho_loaded: float  # worst over those with every design load
    rho_network: float  # worst over those behind every design network
    harmonic_ohm: float  # the objective: worst mean |v / i_h| at +-6 f_0


def _config_of(theta) -> PIConfig:
    f_ci, cv_frac, r_i, r_v, R_ad, f_ff, k_v = (float(t) for t in theta)
    return PIConfig(
        f_current_hz=f_ci,
        f_voltage_hz=cv_frac * f_ci,
        integral_ratio_current=r_i,
        integral_ratio_voltage=r_v,
        active_damping_ohm=R_ad,
        load_feedforward_hz=f_ff,
        voltage_feedforward_gain=k_v,
    )


def evaluate_design(
    params: DGParameters, cfg: PIConfig, plants=None, load_max_pu: float = 0.35
) -> PIDesignPoint:
    """The worst radii and the objective of :func:`design_search` for one PIConfig, over
    ``plants`` (default: :func:`box_plants`)."""
    plants = box_plants() if plants is None else list(plants)
    ctrl = PIController(params, cfg)
    radii = box_spectral_radii(ctrl, plants, load_max_pu)
    law = pi_law(ctrl)
    # the largest design load (fraction 1, listed first) at pf 0.9
    biggest = _design_loads(params, load_max_pu)[DESIGN_LOAD_PF.index(0.9)]
    f_h = 6.0 * params.f_0
    harm = max(
        0.5 * sum(harmonic_impedance(law, unc.apply(params), load, s * f_h) for s in (1, -1))
        for unc in plants
        for load in (None, biggest)
    )
    return PIDesignPoint(
        cfg,
        max(r.unloaded for r in radii),
        max(r.loaded for r in radii),
        max(r.network for r in radii),
        harm,
    )


def design_search(
    params: DGParameters,
    box=(0.1, 0.2, 0.1),
    load_max_pu: float = 0.35,
    rho_max: float = 0.99,
    seed: int = 0,
    maxiter: int = 40,
) -> PIDesignPoint:
    """The search of the module docstring (scipy differential evolution, Sobol start,
    population 12 per parameter, no polish; seeded, so reproducible): 12 minutes on a busy
    2-core machine."""
    if not 0.0 < rho_max < 1.0:
        raise ValueError(f"rho_max must be in (0, 1), got {rho_max!r}")
    plants = box_plants(box)

    def cost(theta) -> float:
        pt = evaluate_design(params, _config_of(theta), plants, load_max_pu)
        worst = max(pt.rho_unloaded, pt.rho_loaded, pt.rho_network)
        return pt.harmonic_ohm if worst <= rho_max else 10.0 + 100.0 * (worst - rho_max)

    res = differential_evolution(
        cost, DESIGN_BOUNDS, seed=seed, maxiter=maxiter, popsize=12, tol=1e-4,
        polish=False, init="sobol",
    )  # fmt: skip
    return evaluate_design(params, _config_of(res.x), plants, load_max_pu)
