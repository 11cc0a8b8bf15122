"""The running maximum of the last ``window`` rows added, per column (a ring buffer).

Shared by lrmpc's learned sets: W-hat_1 (control/preview.py, per candidate mean, two
axes) and L2 (control/model_error.py, six states). Each bound is the largest of its last
``window`` realised errors since the regime started (restart); the maximum is kept and
recomputed over the ring only when the row that leaves it may have been the maximum and
the row that enters does not replace it (a 200 x 6 reduction costs ~5 us; a column that is
always 0, as the stored-input rows of L2 are, would otherwise cost it every step). Rows
are a handful of values, compared as Python floats: cheaper than numpy calls at this size,
and exact (a maximum rounds nothing).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["WindowMax"]


class WindowMax:
    """``add(row)``; ``max`` ((width,) array), ``count`` (rows in the window), ``added``
    (rows since the restart), ``restart()``."""

    def __init__(self, window: int, width: int):
        if window < 1 or width < 1:
            raise ValueError(f"need window >= 1 and width >= 1, got {window!r}, {width!r}")
        self.window = int(window)
        self._rows = np.zeros((self.window, int(width)))
        self.added = 0
        self.max = np.zeros(int(width))
        self.recomputed = 0  # reductions over the whole ring (their cost is the point)

    def restart(self) -> None:
        """A new regime: the rows before it no longer count."""
        self.added = 0
        self.max[:] = 0.0

    @property
    def count(self) -> int:
        return min(self.added, self.window)

    def add(self, row: Sequence[float]) -> None:
        """Add one row (Python floats, finite)."""
        i = self.added % self.window
        current = self.max.tolist()
        leaving_max = False
        if self.added >= self.window:
            leaving = self._rows[i].tolist()
            # the new maximum is max(current, row) unless the leaving value was the
            # maximum of its column and the entering one is smaller
            leaving_max = any(
                a >= b and c < a for a, b, c in zip(leaving, current, row, strict=True)
            )
        self._rows[i] = row
        self.added += 1
        if leaving_max:
            self.max[:] = self._rows.max(axis=0)
            self.recomputed += 1
        else:
            self.max[:] = [max(a, b) for a, b in zip(current, row, strict=True)]
