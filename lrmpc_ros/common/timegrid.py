"""The time grids of a run: control steps k T_s and the plant's fine grid j h.

Events are rounded to the fine grid (documented rounding), and a THD window must hold a
whole number of fundamental cycles on a whole number of fine samples.
"""

from __future__ import annotations

import math
from fractions import Fraction


def grid_index(t: float, h: float) -> int:
    """Index of the fine-grid point j*h nearest to t (ties rounded up)."""
    return int(math.floor(t / h + 0.5 + 1e-9))


def round_to_grid(t: float, h: float) -> float:
    """Round an instant to the nearest point of the fine grid j*h (documented rounding)."""
    return grid_index(t, h) * h


def cycles_per_exact_window(f_0: float, fs: float) -> int:
    """Smallest number of cycles M with an integer number of samples M * fs / f_0."""
    frac = Fraction(fs / f_0).limit_denominator(10**6)
    return frac.denominator
