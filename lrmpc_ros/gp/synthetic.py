"""Synthetic dq load currents of harmonic loads (for tests, benchmarks and the
kernel comparison; not used by the estimator itself).

Phase currents ``i_x = sum_h I_h cos(h (theta - s_x) + phi_h)``, ``s_x = 0, 2pi/3, -2pi/3``,
give the characteristic sequences automatically: h = 1, 7, 13 positive, h = 5, 11
negative. In the dq frame rotating at ``theta = 2 pi f t`` (amplitude-invariant Park,
as in ``lrmpc_ros.common.dg``) the fundamental is a DC part ``(I_1 cos phi_1,
I_1 sin phi_1)`` and the 5th/7th (11th/13th) both appear at 6 f (12 f).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["LoadSegment", "dq_current", "park", "switching_scenario"]

# six-pulse-rectifier-like spectrum, relative to the fundamental: THD = 37.8 %
DEFAULT_HARMONICS: dict[int, tuple[float, float]] = {
    5: (0.30, 0.4),
    7: (0.20, -1.1),
    11: (0.09, 2.0),
    13: (0.07, 0.7),
}


def park(i_abc: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Amplitude-invariant Park transform, (N, 3) -> (N, 2) ``[d, q]``."""
    s = (0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0)
    d = sum(i_abc[:, j] * np.cos(theta - s[j]) for j in range(3)) * (2.0 / 3.0)
    q = -sum(i_abc[:, j] * np.sin(theta - s[j]) for j in range(3)) * (2.0 / 3.0)
    return np.column_stack([d, q])


@dataclass(frozen=True)
class LoadSegment:
    """A load state from ``start`` [s] on: fundamental peak [A], its phase [rad], and
    harmonics ``{order: (amplitude relative to i1, phase rad)}``."""

    start: float = 0.0
    i1: float = 460.0
    phi1: float = -math.acos(0.9)
    harmonics: Mapping[int, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_HARMONICS)
    )


def dq_current(t: np.ndarray, seg: LoadSegment, f: float = 60.0) -> np.ndarray:
    """Noise-free dq current (N, 2) [A] of one load state at times ``t`` [s]."""
    theta = 2.0 * math.pi * f * t
    shifts = (0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0)
    i_abc = np.zeros((t.shape[0], 3))
    comps = {1: (1.0, seg.phi1)} | {int(h): v for h, v in seg.harmonics.items()}
    for h, (rel, ph) in comps.items():
        for j, sx in enumerate(shifts):
            i_abc[:, j] += rel * seg.i1 * np.cos(h * (theta - sx) + ph)
    return park(i_abc, theta)


def switching_scenario(
    n_steps: int = 2000,
    T_s: float = 250e-6,
    f: float = 60.0,
    segments: Sequence[LoadSegment] | None = None,
    noise_std: float = 0.1,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Measured dq load current (n_steps, 2) [A] and its noise-free value.

    Default: 460 A peak at pf 0.9 with 37.8 % THD (5, 7, 11, 13), then at half time a
    switching event: the fundamental rises to 560 A and the harmonics by 30 %
    (relative to the new fundamental they stay at the same share: 37.8 %).
    """
    if segments is None:
        segments = (
            LoadSegment(0.0),
            LoadSegment(
                0.5 * n_steps * T_s,
                i1=560.0,
                phi1=-math.acos(0.85),
                harmonics={
                    h: (r * 460.0 * 1.3 / 560.0, p) for h, (r, p) in DEFAULT_HARMONICS.items()
                },
            ),
        )
    t = np.arange(n_steps) * T_s
    clean = np.zeros((n_steps, 2))
    starts = [s.start for s in segments] + [math.inf]
    for j, seg in enumerate(segments):
        sel = (t >= starts[j]) & (t < starts[j + 1])
        clean[sel] = dq_current(t[sel], seg, f)
    rng = np.random.default_rng(seed)
    return clean + noise_std * rng.standard_normal(clean.shape), clean
