"""lrmpc's learned W_2: the half-widths L2 of the model-error box from its realised values.

Beyond the paper (its W_2 is "predetermined"; ours is the parametric bound of
``parametric_envelope_bound``, the design value). Over the period [t_j, t_{j+1}) the
nominal model z(j+1) = A z(j) + B u(j) + E w_bar(j) + w_2(j) is wrong by

    w_2(j) = z(j+1) - A z(j) - B u(j) - E w_bar_true(j),

with w_bar_true(j) the realised per-interval load current (the preview's map of the
measured samples j-1..j+2, known at step j+2). Per state the largest |w_2| of the last
``window`` periods of the current regime bounds the next one: for exchangeable errors the
next exceeds the largest of n earlier ones with probability 1 / (n + 1), so the learned
L2 is used once n >= ``min_errors`` (confidence 1 - 1/(n+1)); before that, and after every
load change (the preview's change detection), the design L2. The learned value is clipped
to [floor x design, cap x design]: 0 wherever the design is 0 (the stored-input rows of
the delay-augmented state are exact), and allowed above the design where the realised
error is larger (measured: v_q on single-dg-cpl, 39.8 V against the design's 34.2 V), up
to ``cap`` times it, so that one outlier cannot blow the tube up.
"""

from __future__ import annotations

import numpy as np

from lrmpc_ros.control.window_max import WindowMax

__all__ = ["LearnedL2", "RealisedModelErrorBound"]


class LearnedL2:
    """The learned L2's rule: per row the largest of the last ``window`` |errors| added
    since the regime started (:class:`~lrmpc_ros.control.window_max.WindowMax`), used once
    ``min_errors`` are in (confidence 1 - 1/(n+1)) and clipped to [floor, cap] x the design
    L2_design (n,); the errors cover its first ``rows`` rows (the others: 0, clipped).
    ``value()`` is that L2, or None while too few errors are in (the design then)."""

    def __init__(
        self, L2_design, window: int, min_errors: int, floor: float, cap: float, rows=None
    ):
        L2_design = np.asarray(L2_design, dtype=float)
        n = L2_design.shape[0] if L2_design.ndim == 1 else 0
        rows = n if rows is None else int(rows)
        if L2_design.ndim != 1 or not 1 <= rows <= n or (L2_design < 0).any():
            raise ValueError(f"L2_design must be (n,) with n >= {rows} and >= 0")
        if window < 1 or min_errors < 1 or min_errors > window:
            raise ValueError("need 1 <= min_errors <= window")
        if not 0.0 <= floor <= 1.0 <= cap:
            raise ValueError(f"need 0 <= floor <= 1 <= cap, got floor {floor!r}, cap {cap!r}")
        self.min_errors = int(min_errors)
        self._lo, self._hi = floor * L2_design, cap * L2_design
        self._ring = WindowMax(int(window), rows)
        self._L2 = np.zeros(n)

    def restart(self) -> None:
        self._ring.restart()

    def add(self, row) -> None:
        """|errors| of one period (``rows`` Python floats, finite)."""
        self._ring.add(row)

    def value(self) -> np.ndarray | None:
        if self._ring.added < self.min_errors:
            return None
        L2 = self._L2
        L2[: self._ring.max.shape[0]] = self._ring.max
        return np.minimum(np.maximum(L2, self._lo), self._hi)


class RealisedModelErrorBound:
    """``make_step(k, z, w_bar_true_km2, change) -> L2 (n,) or None`` (None: design)
    before the step's solve, ``applied(k, u)`` after it.

    A, B, E: the nominal delay-augmented model; L2_design (n,): the design half-widths.
    """

    def __init__(self, A, B, E, L2_design, window: int, min_errors: int, floor: float, cap: float):
        self.A, self.B, self.E = (np.asarray(M, dtype=float) for M in (A, B, E))
        n = self.A.shape[0]
        self.L2_design = np.asarray(L2_design, dtype=float)
        if self.L2_design.shape != (n,) or (self.L2_design < 0).any():
            raise ValueError(f"L2_design must be (n,) = ({n},) and >= 0")
        self.window, self.min_errors = int(window), int(min_errors)
        # |w_2| of the regime's last periods
        self._bound = LearnedL2(self.L2_design, window, min_errors, floor, cap)
        self._past: list[list | None] = [None] * 3  # [k, z, u] of the last 3 steps
        self.last_error: np.ndarray | None = None  # w_2 of the period scored last
        #: (z(j), u(j), w_bar_true(j), z(j+1)) of that period (the filter estimate's data)
        self.last_period: tuple | None = None

    def restart(self) -> None:
        self._bound.restart()

    def make_step(self, k: int, z, w_bar_true_km2, change: bool) -> np.ndarray | None:
        """Record z(k); score the period k-2 -> k-1 when w_bar_true(k-2) is given; the
        L2 to use at k (None: the design one)."""
        if change:
            self.restart()
        self._past[k % 3] = [k, z, None]  # z: the caller's fresh array, not modified
        a, b = self._past[(k - 2) % 3], self._past[(k - 1) % 3]
        self.last_error = self.last_period = None
        scorable = a is not None and b is not None and a[0] == k - 2 and b[0] == k - 1
        if w_bar_true_km2 is not None and scorable and a[2] is not None:
            w2 = b[1] - (self.A @ a[1] + self.B @ a[2] + self.E @ w_bar_true_km2)
            self.last_error = w2
            self.last_period = (a[1], a[2], w_bar_true_km2, b[1])
            self._bound.add(np.abs(w2).tolist())  # finite: z, u, w_bar_true checked finite
        return self._bound.value()

    def applied(self, k: int, u) -> None:
        """The input u(k) applied at step k (after its solve)."""
        entry = self._past[k % 3]
        if entry is not None and entry[0] == k:
            entry[2] = u
