"""What the estimator returns: :class:`GPPrediction` and the :class:`GPHyperparameters` in use.

A prediction is the GP posterior (eq. (posteriorfun)) of the load current ``w_1 = i_o``
for the offsets 1..H after the last sample, with what the tube needs for W-hat(k)
(eq. (distsethat)): the chi-square radius and the paper's Delta mu. Its arrays are
read-only, so a prediction can be handed to the controller without a copy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AXES", "GPHyperparameters", "GPPrediction", "readonly"]

AXES = 2  # (d, q): one independent GP per axis


def readonly(a: np.ndarray) -> np.ndarray:
    """``a`` itself, made read-only (predictions and tables are shared, never copied)."""
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class GPHyperparameters:
    """Hyperparameters of one axis: ``names`` (kernel parameters, then ``sigma_n``)."""

    kernel: str
    names: tuple[str, ...]
    values: tuple[float, ...]

    def as_dict(self) -> dict[str, float]:
        return dict(zip(self.names, self.values, strict=True))

    def __getitem__(self, name: str) -> float:
        return self.values[self.names.index(name)]


@dataclass(frozen=True, slots=True)
class GPPrediction:
    """Prediction for the offsets ``1..H`` after the last sample (row ``h-1`` is ``k+h``).

    Arrays are read-only; axis 1 (or the only axis) is ``(d, q)``.

    k : time index of the last sample given to ``update`` (None before any).
    mean : (H, 2) predictive mean mu* [A].
    var : (H, 2) predictive variance sigma*^2 [A^2] (of a new measurement if
        ``noisy_prediction``, else of the latent current).
    radius : (H, 2) confidence half-width sqrt(chi2.ppf(confidence, chi2_dof) * var) [A]:
        with 2 dof the half-widths of the box bounding the ellipse of eq. (distsethat).
    dmu : (2,) the paper's Delta mu per axis [A]: max |mu*(t+1) - mu*(t)| of the
        one-step-ahead mean over the last ``dmu_window`` steps.
    dmu_revision : (2,) max over the last ``dmu_window`` steps and over h = 1..H-1 of
        |mu*(k+h | k) - mu*(k+h | k-1)|, how much the prediction of the same instant
        changes from one step to the next [A] (0 for H = 1): the relevant Delta mu
        when the controller uses the per-offset means (see docs/gp.md).
    resid : (2,) max |i_o(t) - mu*(t)| of the one-step-ahead prediction over the last
        ``dmu_window`` steps [A] (empirical check of the band, not part of W-hat).
    innovation : (2,) |i_o(k) - mu*(k)| / sigma*(k) of this update's sample against the
        previous one-step prediction (dimensionless; 0 if there is none or the sample
        is bad). Values >> 3 mean the band was wrong: a switching event, a load step;
        the window then needs ``window`` steps to forget the old regime.
    valid : both axes have >= ``min_valid_samples`` valid samples in the window, the
        mean is not held/prior, and the hyperparameters are fitted (or fitting is off,
        ``refit_interval=0``, so the configured ones are final).
    stale : an axis had no valid sample in the window: its mean is the last valid
        value (or ``prior_mean``) and its variance the prior one.
    fitted : the hyperparameters come from a fit (False: the configured initial ones).
    fit_failed : the last fit failed for some axis (its last good values are kept).
    bad_sample : the sample of this update was rejected (non-finite, out of range,
        wrong shape, or a time index not after the previous one).
    fast_path : the precomputed weights were used for both axes.
    n_samples : (d, q) valid samples in the window.
    fit_count : number of fits adopted so far (changes when var/radius change).
    hyperparameters : (d, q) :class:`GPHyperparameters` in use.
    """

    k: int | None
    mean: np.ndarray
    var: np.ndarray
    radius: np.ndarray
    dmu: np.ndarray
    dmu_revision: np.ndarray
    resid: np.ndarray
    innovation: np.ndarray
    valid: bool
    stale: bool
    fitted: bool
    fit_failed: bool
    bad_sample: bool
    fast_path: bool
    n_samples: tuple[int, int]
    fit_count: int
    hyperparameters: tuple[GPHyperparameters, GPHyperparameters]

    @property
    def horizon(self) -> int:
        return self.mean.shape[0]

    @property
    def offsets(self) -> np.ndarray:
        """Offsets 1..H of the rows."""
        return np.arange(1, self.mean.shape[0] + 1)

    @property
    def half_width(self) -> np.ndarray:
        """(H, 2) half-widths of the box W-hat for w_1: radius + dmu [A]."""
        return self.radius + self.dmu[None, :]
