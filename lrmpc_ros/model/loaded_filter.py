"""The delay-augmented LC filter with a series R-L load attached, for robustness checks.

The controllers model the load current i_o as a measured input held over a period
(lc_filter.py). A real load is a dynamic element driven by the capacitor voltage; a
series R-L load in the dq frame obeys

    L_l di_o/dt = v - R_l i_o - j omega L_l i_o,

and the capacitor sees it through E_c i_o (eq. (4)). With the load current as two more
states the plant is LTI again; discretised exactly with the same computation delay as
:func:`~lrmpc_ros.model.lc_filter.delay_augmented_model`, state
s = [v_d, v_q, i_fd, i_fq, i_od, i_oq, u_d(k-1), u_q(k-1)]:

    s(k+1) = A s(k) + B u(k).

A controller whose law is linear in its state z = [x; u(k-1)] and the measured i_o closes
the loop on this model (control/robust_design.py): the load's own feedback through the
voltage is what the zero-load check misses.
"""

from __future__ import annotations

import math

import numpy as np

from lrmpc_ros.model.lc_filter import augment_delay, continuous_matrices, discretise_zoh

__all__ = ["LOAD_STATES", "OBSERVED_STATES", "loaded_delay_augmented_model", "series_rl_load"]

#: rows of s: the filter state and u(k-1) (what the controller's z holds) and the load
OBSERVED_STATES = (0, 1, 2, 3, 6, 7)
LOAD_STATES = (4, 5)


def series_rl_load(S_va: float, pf: float, V_ll: float, omega: float) -> tuple[float, float]:
    """(R_l, L_l) of a series R-L load drawing S_va at power factor pf (0 < pf < 1) at the
    line-to-line rms voltage V_ll and angular frequency omega."""
    for name, v in (("S_va", S_va), ("V_ll", V_ll), ("omega", omega)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    if not 0.0 < pf < 1.0:
        raise ValueError(f"pf must be in (0, 1), got {pf!r}")
    Z = V_ll**2 / S_va
    return Z * pf, Z * math.sqrt(1.0 - pf**2) / omega


def loaded_delay_augmented_model(
    R_f: float,
    L_f: float,
    C_f: float,
    omega: float,
    T_s: float,
    delay: float,
    R_l: float,
    L_l: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(A (8, 8), B (8, 2)) of the module docstring, exact ZOH with the delay."""
    if not (0.0 <= delay < T_s):
        raise ValueError(f"delay must satisfy 0 <= delay < T_s, got delay={delay}, T_s={T_s}")
    for name, v in (("R_l", R_l), ("L_l", L_l)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    A_f, B_f, E_f = continuous_matrices(R_f, L_f, C_f, omega)
    A_c = np.zeros((6, 6))
    A_c[:4, :4] = A_f
    A_c[:4, 4:] = E_f
    A_c[4:, :2] = np.eye(2) / L_l
    A_c[4:, 4:] = [[-R_l / L_l, omega], [-omega, -R_l / L_l]]
    B_c = np.zeros((6, 2))
    B_c[:4] = B_f
    Phi, _ = discretise_zoh(A_c, B_c, T_s)
    return augment_delay(A_c, B_c, Phi, T_s, delay)
