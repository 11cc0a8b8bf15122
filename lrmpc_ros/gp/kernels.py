"""Stationary covariance functions of the time index (lags in sampling periods).

Both kernels are functions of the lag ``tau = k_i - k_j`` only, written in the paper's
form (no factor 1/2 in the squared exponential, paper README item 6)::

    se:        c(tau) = h^2 exp(-(tau / lam)^2)
    harmonic:  c(tau) = h^2 exp(-(tau / lam)^2)
                        + E(tau) * sum_j a_j^2 cos(2 pi f_j tau)
               E(tau) = exp(-(tau / lam_env)^2)   (envelope=True)   or 1

``lam`` and ``lam_env`` are in samples, ``f_j`` in cycles per sample
(``order_j * f_0 * T_s``), ``h`` and ``a_j`` in the unit of the data (A). The usual
length scale is ``l = lam / sqrt(2)`` (scikit-learn ``RBF(length_scale=lam/sqrt(2))``).

A kernel object is stateless; its parameters are passed as a 1-D array ``p`` of
positive values in the order of :attr:`param_names` (the noise ``sigma_n`` is *not* a
kernel parameter, it is handled by the GP). :meth:`grad` returns derivatives with
respect to ``log p_i`` (the fit works in log space).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SEKernel", "HarmonicKernel", "make_kernel"]


@dataclass(frozen=True)
class SEKernel:
    """Squared exponential ``h^2 exp(-(tau/lam)^2)``; parameters ``(h, lambda)``."""

    name: str = "se"

    @property
    def param_names(self) -> tuple[str, ...]:
        return ("h", "lambda")

    def __call__(self, tau: np.ndarray, p: np.ndarray) -> np.ndarray:
        h, lam = p[0], p[1]
        r = np.asarray(tau, dtype=float) / lam
        return (h * h) * np.exp(-(r * r))

    def grad(self, tau: np.ndarray, p: np.ndarray) -> list[np.ndarray]:
        r = np.asarray(tau, dtype=float) / p[1]
        r2 = r * r
        k = (p[0] * p[0]) * np.exp(-r2)
        return [2.0 * k, 2.0 * k * r2]


@dataclass(frozen=True)
class HarmonicKernel:
    """SE plus cosines at fixed frequencies ``freqs`` (cycles per sample).

    Parameters ``(h, lambda, a_1, ..., a_J[, lambda_env])``. In the dq frame the
    5th (negative sequence) and 7th (positive sequence) harmonics both appear at
    ``6 f_0``, the 11th and 13th at ``12 f_0``: ``orders=(6, 12)``. A pure cosine
    component (``envelope=False``) is a sinusoid of random amplitude and phase that
    never changes; the envelope lets amplitude, phase and (slightly) frequency drift
    on the time scale ``lambda_env``.
    """

    freqs: tuple[float, ...] = ()
    orders: tuple[int, ...] = ()
    envelope: bool = True
    name: str = "harmonic"

    def __post_init__(self) -> None:
        if len(self.freqs) == 0:
            raise ValueError("freqs must contain at least one frequency")
        if len(self.orders) not in (0, len(self.freqs)):
            raise ValueError("orders must be empty or as long as freqs")
        for f in self.freqs:
            if not (math.isfinite(f) and 0.0 < f <= 0.5):
                raise ValueError(
                    f"freqs must be in (0, 0.5] cycles per sample (below Nyquist), got {f!r}"
                )

    @property
    def param_names(self) -> tuple[str, ...]:
        labels = self.orders if self.orders else tuple(range(1, len(self.freqs) + 1))
        names = ("h", "lambda") + tuple(f"a{o}" for o in labels)
        return names + (("lambda_env",) if self.envelope else ())

    def _parts(self, tau: np.ndarray, p: np.ndarray):
        tau = np.asarray(tau, dtype=float)
        r = tau / p[1]
        r2 = r * r
        se = (p[0] * p[0]) * np.exp(-r2)
        cos_terms = [
            (p[2 + j] * p[2 + j]) * np.cos((2.0 * math.pi * f) * tau)
            for j, f in enumerate(self.freqs)
        ]
        if self.envelope:
            re = tau / p[2 + len(self.freqs)]
            re2 = re * re
            env = np.exp(-re2)
        else:
            re2 = None
            env = None
        return se, r2, cos_terms, env, re2

    def __call__(self, tau: np.ndarray, p: np.ndarray) -> np.ndarray:
        se, _, cos_terms, env, _ = self._parts(tau, p)
        periodic = cos_terms[0].copy()
        for c in cos_terms[1:]:
            periodic += c
        if env is not None:
            periodic *= env
        return se + periodic

    def grad(self, tau: np.ndarray, p: np.ndarray) -> list[np.ndarray]:
        se, r2, cos_terms, env, re2 = self._parts(tau, p)
        out = [2.0 * se, 2.0 * se * r2]
        if env is None:
            out.extend(2.0 * c for c in cos_terms)
        else:
            out.extend(2.0 * c * env for c in cos_terms)
            periodic = cos_terms[0].copy()
            for c in cos_terms[1:]:
                periodic += c
            out.append(2.0 * periodic * env * re2)
        return out


def make_kernel(
    kind: str,
    *,
    orders: tuple[int, ...] = (6, 12),
    f_0: float = 60.0,
    T_s: float = 250e-6,
    envelope: bool = True,
) -> SEKernel | HarmonicKernel:
    """Kernel by name: ``'se'`` or ``'harmonic'`` (cosines at ``order * f_0 * T_s`` cycles
    per sample: the orders are multiples of the fundamental ``f_0`` [Hz] as seen in dq,
    ``T_s`` [s] the sampling period)."""
    if kind == "se":
        return SEKernel()
    if kind == "harmonic":
        freqs = tuple(float(o) * f_0 * T_s for o in orders)
        return HarmonicKernel(freqs=freqs, orders=tuple(int(o) for o in orders), envelope=envelope)
    raise ValueError(f"kernel must be 'se' or 'harmonic', got {kind!r}")
