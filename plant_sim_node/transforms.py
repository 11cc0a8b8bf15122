"""Clarke/Park transforms in the project's convention (amplitude invariant, d-axis on phase a).

    x_d =  2/3 [x_a cos th + x_b cos(th - 2pi/3) + x_c cos(th + 2pi/3)]
    x_q = -2/3 [x_a sin th + x_b sin(th - 2pi/3) + x_c sin(th + 2pi/3)]

so that a balanced set ``x_a = X cos(th + phi)`` gives ``x_d + j x_q = X e^{j phi}``.
The space vector is ``x_s = 2/3 (x_a + a x_b + a^2 x_c)`` (a = e^{j 2pi/3}) and
``x_d + j x_q = x_s e^{-j th}``. The inverse assumes no zero sequence (three-wire system).

All functions are vectorised: ``theta`` may be a scalar or an array broadcasting with the
last axis of the abc data (shape (3, n)).
"""

from __future__ import annotations

import numpy as np

TWO_PI_3 = 2.0 * np.pi / 3.0


def clarke(x_abc):
    """abc (3, ...) -> alpha, beta (amplitude invariant, zero sequence dropped)."""
    x = np.asarray(x_abc, dtype=float)
    alpha = (2.0 * x[0] - x[1] - x[2]) / 3.0
    beta = (x[1] - x[2]) / np.sqrt(3.0)
    return alpha, beta


def inv_clarke(alpha, beta):
    """alpha, beta -> abc array (3, ...), zero-sequence free."""
    alpha = np.asarray(alpha, dtype=float)
    beta = np.asarray(beta, dtype=float)
    s3 = np.sqrt(3.0) / 2.0
    return np.stack([alpha, -0.5 * alpha + s3 * beta, -0.5 * alpha - s3 * beta])


def park(x_abc, theta):
    """abc (3, ...) at angle theta -> (x_d, x_q)."""
    alpha, beta = clarke(x_abc)
    c = np.cos(theta)
    s = np.sin(theta)
    return c * alpha + s * beta, -s * alpha + c * beta


def inv_park(x_d, x_q, theta):
    """(x_d, x_q) at angle theta -> abc array (3, ...)."""
    x_d = np.asarray(x_d, dtype=float)
    x_q = np.asarray(x_q, dtype=float)
    c = np.cos(theta)
    s = np.sin(theta)
    return inv_clarke(c * x_d - s * x_q, s * x_d + c * x_q)
