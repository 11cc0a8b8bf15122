"""The sliding window of samples the GP conditions on (paper README item 5).

The paper trains on every sample ``[0..k-1]``, O(k^3) per step; here the predictor sees
the last ``window`` samples and a fit the last ``fit_window``. :class:`SampleWindow`
keeps the last ``max(window, fit_window)`` samples of both axes with a validity mask in
a doubled ring buffer (every sample is written twice, so the newest ``m`` samples are
always one contiguous view: no copy per step). It also keeps, per axis, when the
window was last incomplete (a missing sample, a gap in the time index, a change-point
restart), which decides between the fast path and the slower exact paths of
:mod:`lrmpc_ros.gp.window_posterior`.
"""

from __future__ import annotations

import numpy as np

from .prediction import AXES

__all__ = ["SampleWindow"]


class SampleWindow:
    """The last ``capacity`` samples ``i_o = (i_od, i_oq)`` [A] and their validity.

    Parameters
    ----------
    window : samples the predictor conditions on (``n``).
    capacity : samples kept (>= ``window``; the fit's ``fit_window`` when larger).
    prior_mean : (2,) value held before any valid sample [A].
    hold_bad_samples : bad-sample policy ``'hold'`` (True: a bad value is replaced by
        the last valid one of its axis) or ``'skip'`` (False: a missing sample).
    """

    def __init__(
        self, window: int, capacity: int, prior_mean: np.ndarray, hold_bad_samples: bool
    ) -> None:
        if not 2 <= window <= capacity:
            raise ValueError(f"window must be in [2, capacity={capacity}], got {window}")
        self._n = window
        self._capacity = capacity
        self._hold = hold_bad_samples
        self._values = np.zeros((2 * capacity, AXES))
        self._valid = np.zeros((2 * capacity, AXES), dtype=bool)
        self._newest = capacity - 1  # slot of the newest sample in the first half
        self.k_last: int | None = None
        # per axis: time index of the newest missing sample; the window is full on an axis
        # once ``window`` samples followed it
        self._last_missing = [0, 0]
        # per axis: time index of the last change-point restart (older samples not used)
        self._restart_k: list[int | None] = [None, None]
        self.last_valid = np.array(prior_mean, dtype=float)
        self._have_valid = [False, False]

    # --- one sample ---------------------------------------------------------------------
    def follows(self, k: int) -> bool:
        """Whether ``k`` may be the next sample: after the last one (or the first)."""
        return self.k_last is None or k > self.k_last

    def advance_to(self, k: int) -> bool:
        """Make room for the sample at ``k``: the steps skipped since the last one become
        missing samples. True if ``k`` directly follows the last sample."""
        if self.k_last is None:
            self._last_missing = [k - 1, k - 1]
            return False
        if k == self.k_last + 1:
            return True
        missing_row = np.full(AXES, np.nan)
        none_valid = np.zeros(AXES, dtype=bool)
        for _ in range(min(k - self.k_last - 1, self._capacity)):
            self._write(missing_row, none_valid)
        self._last_missing = [k - 1, k - 1]
        return False

    def apply_bad_sample_policy(
        self, k: int, x: np.ndarray, bad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The values and the validity mask stored for the sample ``x`` at ``k`` whose axes
        ``bad`` were rejected: held at the last valid value, or missing."""
        valid = np.ones(AXES, dtype=bool)
        if not bad.any():
            return x, valid
        x = x.copy()  # x may be a view of the caller's array
        for a in range(AXES):
            if not bad[a]:
                continue
            if self._hold and self._have_valid[a]:
                x[a] = self.last_valid[a]
            else:
                x[a] = np.nan
                valid[a] = False
                self._last_missing[a] = k
        return x, valid

    def restart(self, a: int, k: int) -> None:
        """Change point on axis ``a`` at ``k``: the samples before ``k`` no longer count for
        the prediction (a fit still sees them)."""
        self._restart_k[a] = k
        self._last_missing[a] = max(self._last_missing[a], k - 1)

    def push(self, k: int, x: np.ndarray, valid: np.ndarray, usable: np.ndarray) -> None:
        """Store the sample at ``k``; ``usable`` axes (valid and not held) update the last
        valid value."""
        self._write(x, valid)
        for a in range(AXES):
            if usable[a]:
                self.last_valid[a] = x[a]
                self._have_valid[a] = True
        self.k_last = k

    def _write(self, x: np.ndarray, valid: np.ndarray) -> None:
        p = self._newest + 1
        if p == self._capacity:
            p = 0
        self._newest = p
        self._values[p] = x
        self._values[p + self._capacity] = x
        self._valid[p] = valid
        self._valid[p + self._capacity] = valid

    # --- views --------------------------------------------------------------------------
    def latest(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Views (m, 2) of the newest ``m`` values and validity flags, oldest first."""
        end = self._newest + self._capacity + 1
        return self._values[end - m : end], self._valid[end - m : end]

    def is_full(self, a: int, k: int) -> bool:
        """Axis ``a`` has ``window`` valid samples after the newest missing one, at ``k``."""
        return k - self._last_missing[a] >= self._n

    def prediction_mask(self, k: int) -> np.ndarray:
        """(n, 2) validity of the prediction window at ``k``, without the samples before a
        change-point restart (a copy if a restart applies, else a view)."""
        valid = self.latest(self._n)[1]
        first = k - self._n + 1
        for a in range(AXES):
            restart_k = self._restart_k[a]
            if restart_k is not None and restart_k > first:
                if valid.base is not None:
                    valid = valid.copy()
                valid[: restart_k - first, a] = False
        return valid

    def data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the prediction window: time indices (n,), values (n, 2), valid mask."""
        n = self._n
        values, valid = self.latest(n)
        k = 0 if self.k_last is None else self.k_last
        return np.arange(k - n + 1, k + 1), values.copy(), valid.copy()
