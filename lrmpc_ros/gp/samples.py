"""Reading one untrusted sample ``(k, i_o)``: the estimator's update never raises on bad input.

A time index that is not an integer and a sample that is not two numbers are turned
into ``None`` and NaNs here; what the window then does with them (missing sample, held
value) is the bad-sample policy of :mod:`lrmpc_ros.gp.window`.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from .prediction import AXES

__all__ = ["out_of_range", "parse_sample", "parse_time_index"]


def parse_time_index(k: Any) -> int | None:
    """The integer time index, or None (bool, non-integral, non-finite, not a number)."""
    if isinstance(k, (bool, np.bool_)):
        return None
    try:
        return operator.index(k)
    except TypeError:
        pass
    try:
        kf = float(k)
    except (TypeError, ValueError):
        return None
    return int(kf) if math.isfinite(kf) and kf.is_integer() else None


def parse_sample(i_o: Any) -> np.ndarray:
    """(2,) float array of the sample ``(i_od, i_oq)`` [A]; NaNs if it is not two numbers."""
    try:
        a, b = i_o
        return np.array((float(a), float(b)))
    except (TypeError, ValueError, OverflowError):
        pass
    try:
        x = np.asarray(i_o, dtype=float).reshape(-1)
        if x.shape[0] == AXES:
            return x
    except (TypeError, ValueError, OverflowError):
        pass
    return np.full(AXES, np.nan)


def out_of_range(x: np.ndarray, max_abs: float) -> np.ndarray:
    """(2,) bool: the axes of ``x`` that are NaN, infinite or beyond ``max_abs`` [A]."""
    return np.array([not (abs(x[0]) <= max_abs), not (abs(x[1]) <= max_abs)])
