"""The estimator's memory of its own recent predictions: innovation, Delta mu, revision, resid.

W-hat(k) of eq. (distsethat) adds to the chi-square radius the paper's Delta mu, a bound
on the change of the predicted mean from one step to the next, ``||mu*(t+1) - mu*(t)||
<= Delta mu``. It is estimated here as the running maximum over the last ``dmu_window``
steps of ``|mu*(k+1 | k) - mu*(k | k-1)|``, next to two running maxima of the same kind
(``dmu_revision``: how far the prediction of one instant moves between steps; ``resid``:
the one-step error) and the innovation of the newest sample.
"""

from __future__ import annotations

import numpy as np

from .prediction import AXES, readonly

__all__ = ["PredictionHistory"]

_ZERO2 = readonly(np.zeros(AXES))


class PredictionHistory:
    """Running maxima of the last ``steps`` predictions and the newest sample's innovation."""

    def __init__(self, steps: int) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        # one ring for the three running maxima: columns dmu (0:2), revision (2:4), resid (4:6)
        self._ring = np.zeros((steps, 3 * AXES))
        self._row = 0
        self._mean_prev: np.ndarray | None = None  # (H, 2) previous prediction
        self._var1_prev: np.ndarray | None = None  # (2,) its one-step variance
        self.innovation = _ZERO2

    def forget(self) -> None:
        """A gap in the time index: the previous prediction was not for this step."""
        self._mean_prev = None

    def score(self, x: np.ndarray, usable: np.ndarray) -> np.ndarray:
        """The sample ``x`` against the previous one-step prediction: its error enters
        ``resid`` and the returned innovation |x - mu*| / sigma* (0 on unusable axes)."""
        if self._mean_prev is not None:
            r = np.abs(x - self._mean_prev[0])
            r[~usable] = 0.0
            self._ring[self._row, 4:6] = r
            self.innovation = readonly(r / np.sqrt(np.maximum(self._var1_prev, 1e-300)))
        else:
            self._ring[self._row, 4:6] = 0.0
            self.innovation = _ZERO2
        return self.innovation

    def record(self, mean: np.ndarray, var: np.ndarray) -> tuple[np.ndarray, ...]:
        """Remember the prediction ``mean``, ``var`` (H, 2) of this step and return the
        running maxima ``(dmu, dmu_revision, resid)``, each (2,) [A]."""
        row, prev, ring = self._row, self._mean_prev, self._ring
        if prev is not None:
            ring[row, 0:2] = np.abs(mean[0] - prev[0])
            if mean.shape[0] > 1:
                ring[row, 2:4] = np.abs(mean[:-1] - prev[1:]).max(axis=0)
        else:
            ring[row, 0:4] = 0.0
        self._mean_prev = mean
        self._var1_prev = var[0]
        self._row = row + 1 if row + 1 < ring.shape[0] else 0
        mx = ring.max(axis=0)
        return readonly(mx[0:2]), readonly(mx[2:4]), readonly(mx[4:6])
