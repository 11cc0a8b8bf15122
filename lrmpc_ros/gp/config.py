"""Configuration of the GP load-current estimator (:class:`GPConfig`).

Units: currents and current-like hyperparameters (``h``, ``a_j``, ``sigma_n``,
``max_abs``, ``prior_mean``) in A; length scales in samples (sampling periods
``T_s``); ``f_0`` in Hz; ``T_s`` in s; intervals and latencies in control steps.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from .fit import MEAN_MODES
from .kernels import HarmonicKernel, SEKernel, make_kernel

__all__ = ["GPConfig", "KERNELS", "REFIT_MODES", "BAD_SAMPLE_POLICIES"]

KERNELS = ("se", "harmonic")
REFIT_MODES = ("sync", "thread", "process")
BAD_SAMPLE_POLICIES = ("skip", "hold")


def _int(name: str, v: Any, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    v = int(v)
    if lo is not None and v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"{name} must be <= {hi}, got {v}")
    return v


def _pos(name: str, v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError(f"{name} must be a number, got {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not (math.isfinite(f) and f > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    return f


def _bool(name: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name} must be a bool, got {v!r}")
    return bool(v)


def _choice(name: str, v: Any, options: tuple[str, ...]) -> str:
    if v not in options:
        raise ValueError(f"{name} must be one of {options}, got {v!r}")
    return str(v)


def _bounds(name: str, v: Any) -> tuple[float, float]:
    try:
        lo, hi = v
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {v!r}") from None
    lo, hi = _pos(name, lo), _pos(name, hi)
    if lo > hi:
        raise ValueError(f"{name} must be ordered (low <= high), got {v!r}")
    return (lo, hi)


@dataclass(frozen=True)
class GPConfig:
    """Settings of :class:`~lrmpc_ros.gp.estimator.GPLoadEstimator` (defaults documented).

    Model
    -----
    window : training window, the last ``n`` samples (48 = 12 ms, 4.3 periods of the
        360 Hz dq ripple; see docs/gp.md for the sweep behind the choice).
    horizon : number of predicted offsets ``H`` (1..H after the last sample).
    kernel : ``'se'`` (paper) or ``'harmonic'`` (SE + cosines at ``harmonic_orders``
        times ``f_0`` as seen in dq).
    mean : ``'constant'`` (default: constant mean estimated by GLS with a flat prior,
        its uncertainty in the variance; fitted by REML), ``'window'`` (subtract the
        plain window mean, like scikit-learn ``normalize_y`` without scaling; REML),
        ``'zero'`` (the paper's zero-mean prior; ML). All are linear in the data.
    noisy_prediction : variance of a new *measurement* (adds ``sigma_n^2``; default)
        rather than of the latent current.
    confidence, chi2_dof : radius = sqrt(chi2.ppf(confidence, chi2_dof) * var) per
        axis (2 dof: the box bounding the 2-D ellipse of eq. (distsethat)).
    share_hyperparameters : one hyperparameter set for d and q (joint likelihood)
        instead of one per axis (default False: per axis).

    Hyperparameters (initial value, bounds of the fit)
    --------------------------------------------------
    h [A], lengthscale [samples] (the paper's lambda), sigma_n [A] (noise standard
    deviation; 0.1 A is the project's sensor noise of variance 0.01 A^2, the paper's
    number read in A^2, and it is also the lower bound: the fitted noise cannot
    fall below the known sensor noise), harmonic_amplitude [A] (initial a_j for all
    j), envelope_lengthscale [samples]; ``*_bounds`` = (low, high), positive, ordered.
    harmonic_orders, f_0 [Hz], T_s [s]: cosine frequencies order * f_0 * T_s cycles per
    sample (f_0 the fundamental, T_s the sampling period of the DG's controller).
    envelope : multiply the cosines by an SE envelope of length ``envelope_lengthscale``.

    Fitting
    -------
    refit_interval : steps between fit starts (default 400 = 0.1 s; 0: never fit, keep
        the initial values). The first fit starts once ``min_fit_samples`` are there.
    refit_latency : a fit started at step k (from a snapshot of the data up to k) is
        adopted at the first update with time index >= k + refit_latency; the worker
        is joined there if it has not finished. Must be <= refit_interval. Default 400
        (0.1 s; a fit costs 20-40 ms of CPU, so there is margin on a loaded machine).
        Until the first adoption the prediction is not ``valid``.
    refit_mode : ``'thread'`` (default), ``'process'`` (a spawned worker: no GIL
        contention with the control loop) or ``'sync'`` (computed inline at the start
        step, adopted at the same later step). All three give identical numbers.
    fit_window : samples used by the fit (None: 8 * ``window`` = 384 samples, 96 ms),
        cut into chunks of ``window`` samples treated as independent windows (the fit
        then costs about as much as one window; short fit data bias the amplitude
        low and the band covers too little, see docs/gp.md).
    min_fit_samples : valid samples an axis needs before it is fitted (None: ``window``).
    n_restarts, max_iter, seed : L-BFGS-B restarts (besides the warm start), iterations
        per start, seed of the restart points (seeded per fit and axis).

    Data handling
    -------------
    bad_sample_policy : ``'skip'`` (non-finite or out-of-range samples are missing
        data; the GP conditions on the valid ones) or ``'hold'`` (replaced by the
        last valid value of that axis).
    max_abs [A] : samples with ``|i| > max_abs`` are bad samples.
    dmu_window : steps over which dmu (max change of the one-step mean) and resid
        (max one-step error) are taken (None: ``window``).
    min_valid_samples : the prediction is ``valid`` when both axes have at least this
        many valid samples in the window (None: ``window``).
    prior_mean [A] : (d, q) mean predicted before any valid sample was seen.
    changepoint_sigma : None (default, the plain GP) or a threshold: a sample whose
        one-step error exceeds this many predicted standard deviations (``innovation``)
        starts a new window on its axis (the older samples are no longer used for the
        prediction; the fit still sees them). Beyond the paper: it stops the SE
        kernel's overshoot after a load step (docs/gp.md).
    """

    window: int = 48
    horizon: int = 6
    kernel: str = "se"
    mean: str = "constant"
    noisy_prediction: bool = True
    confidence: float = 0.95
    chi2_dof: int = 2
    share_hyperparameters: bool = False
    h: float = 50.0
    h_bounds: tuple[float, float] = (1e-2, 2e3)
    lengthscale: float = 8.0
    lengthscale_bounds: tuple[float, float] = (1.0, 1e3)
    sigma_n: float = 0.1
    sigma_n_bounds: tuple[float, float] = (0.1, 100.0)
    harmonic_orders: tuple[int, ...] = (6, 12)
    f_0: float = 60.0
    T_s: float = 250e-6
    harmonic_amplitude: float = 20.0
    harmonic_amplitude_bounds: tuple[float, float] = (1e-3, 2e3)
    envelope: bool = True
    envelope_lengthscale: float = 200.0
    envelope_lengthscale_bounds: tuple[float, float] = (10.0, 1e5)
    refit_interval: int = 400
    refit_latency: int = 400
    refit_mode: str = "thread"
    fit_window: int | None = None
    min_fit_samples: int | None = None
    n_restarts: int = 2
    max_iter: int = 100
    seed: int = 0
    bad_sample_policy: str = "skip"
    max_abs: float = 1e5
    dmu_window: int | None = None
    min_valid_samples: int | None = None
    prior_mean: tuple[float, float] = (0.0, 0.0)
    changepoint_sigma: float | None = None

    def __post_init__(self) -> None:
        # normalised in place (a frozen dataclass: object.__setattr__), in field order
        self._check_model()
        self._check_hyperparameters()
        self._check_harmonics()
        self._check_fitting()
        self._check_data_handling()

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def _check_model(self) -> None:
        self._set("window", _int("window", self.window, lo=2))
        self._set("horizon", _int("horizon", self.horizon, lo=1))
        self._set("kernel", _choice("kernel", self.kernel, KERNELS))
        self._set("mean", _choice("mean", self.mean, MEAN_MODES))
        self._set("noisy_prediction", _bool("noisy_prediction", self.noisy_prediction))
        conf = _pos("confidence", self.confidence)
        if not conf < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence!r}")
        self._set("confidence", conf)
        self._set("chi2_dof", _int("chi2_dof", self.chi2_dof, lo=1))
        share = _bool("share_hyperparameters", self.share_hyperparameters)
        self._set("share_hyperparameters", share)

    def _check_hyperparameters(self) -> None:
        for name in ("h", "lengthscale", "sigma_n", "harmonic_amplitude", "envelope_lengthscale"):
            v = _pos(name, getattr(self, name))
            b = _bounds(f"{name}_bounds", getattr(self, f"{name}_bounds"))
            if not (b[0] <= v <= b[1]):
                raise ValueError(f"{name}={v!r} must lie within {name}_bounds={b}")
            self._set(name, v)
            self._set(f"{name}_bounds", b)

    def _check_harmonics(self) -> None:
        try:
            orders = tuple(self.harmonic_orders)
        except TypeError:
            raise ValueError(
                f"harmonic_orders must be a sequence of integers, got {self.harmonic_orders!r}"
            ) from None
        if not orders:
            raise ValueError("harmonic_orders must not be empty")
        orders = tuple(_int("harmonic_orders", o, lo=1) for o in orders)
        self._set("harmonic_orders", orders)
        self._set("f_0", _pos("f_0", self.f_0))
        self._set("T_s", _pos("T_s", self.T_s))
        if self.kernel == "harmonic":
            for o in orders:
                if not o * self.f_0 * self.T_s < 0.5:
                    raise ValueError(
                        f"harmonic_orders: {o} * f_0 = {o * self.f_0} Hz is not below the "
                        f"Nyquist frequency {0.5 / self.T_s} Hz"
                    )
        self._set("envelope", _bool("envelope", self.envelope))

    def _check_fitting(self) -> None:
        self._set("refit_interval", _int("refit_interval", self.refit_interval, lo=0))
        self._set("refit_latency", _int("refit_latency", self.refit_latency, lo=0))
        if self.refit_interval > 0 and self.refit_latency > self.refit_interval:
            raise ValueError(
                f"refit_latency ({self.refit_latency}) must be <= refit_interval "
                f"({self.refit_interval})"
            )
        self._set("refit_mode", _choice("refit_mode", self.refit_mode, REFIT_MODES))
        if self.fit_window is not None:
            self._set("fit_window", _int("fit_window", self.fit_window, lo=2))
        if self.min_fit_samples is not None:
            self._set("min_fit_samples", _int("min_fit_samples", self.min_fit_samples, lo=2))
            if self.min_fit_samples > self.n_fit:
                raise ValueError(
                    f"min_fit_samples ({self.min_fit_samples}) must be <= fit_window ({self.n_fit})"
                )
        self._set("n_restarts", _int("n_restarts", self.n_restarts, lo=0))
        self._set("max_iter", _int("max_iter", self.max_iter, lo=1))
        self._set("seed", _int("seed", self.seed, lo=0))

    def _check_data_handling(self) -> None:
        policy = _choice("bad_sample_policy", self.bad_sample_policy, BAD_SAMPLE_POLICIES)
        self._set("bad_sample_policy", policy)
        self._set("max_abs", _pos("max_abs", self.max_abs))
        if self.dmu_window is not None:
            self._set("dmu_window", _int("dmu_window", self.dmu_window, lo=1))
        if self.min_valid_samples is not None:
            n = _int("min_valid_samples", self.min_valid_samples, lo=1, hi=self.window)
            self._set("min_valid_samples", n)
        try:
            pm = tuple(float(x) for x in self.prior_mean)
        except (TypeError, ValueError):
            raise ValueError(
                f"prior_mean must be a pair of numbers, got {self.prior_mean!r}"
            ) from None
        if len(pm) != 2 or not all(math.isfinite(x) for x in pm):
            raise ValueError(
                f"prior_mean must be two finite numbers (d, q), got {self.prior_mean!r}"
            )
        self._set("prior_mean", pm)
        if self.changepoint_sigma is not None:
            self._set("changepoint_sigma", _pos("changepoint_sigma", self.changepoint_sigma))

    def build_kernel(self) -> SEKernel | HarmonicKernel:
        """The covariance function of ``kernel`` with these orders, f_0, T_s, envelope."""
        return make_kernel(
            self.kernel,
            orders=self.harmonic_orders,
            f_0=self.f_0,
            T_s=self.T_s,
            envelope=self.envelope,
        )

    # --- resolved defaults ------------------------------------------------------------
    @property
    def n_fit(self) -> int:
        """Samples used by the fit (``fit_window`` or 8 * ``window``)."""
        return 8 * self.window if self.fit_window is None else self.fit_window

    @property
    def n_min_fit(self) -> int:
        return (
            min(self.window, self.n_fit) if self.min_fit_samples is None else self.min_fit_samples
        )

    @property
    def n_dmu(self) -> int:
        return self.window if self.dmu_window is None else self.dmu_window

    @property
    def n_min_valid(self) -> int:
        return self.window if self.min_valid_samples is None else self.min_valid_samples

    # --- hyperparameter vectors -------------------------------------------------------
    def theta0(self) -> np.ndarray:
        """Initial ``theta`` (kernel parameters then sigma_n) for the configured kernel."""
        v = [self.h, self.lengthscale]
        if self.kernel == "harmonic":
            v += [self.harmonic_amplitude] * len(self.harmonic_orders)
            if self.envelope:
                v.append(self.envelope_lengthscale)
        v.append(self.sigma_n)
        return np.array(v, dtype=float)

    def theta_bounds(self) -> np.ndarray:
        """Bounds (P, 2) matching :meth:`theta0`."""
        b = [self.h_bounds, self.lengthscale_bounds]
        if self.kernel == "harmonic":
            b += [self.harmonic_amplitude_bounds] * len(self.harmonic_orders)
            if self.envelope:
                b.append(self.envelope_lengthscale_bounds)
        b.append(self.sigma_n_bounds)
        return np.array(b, dtype=float)

    # --- (de)serialisation ------------------------------------------------------------
    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> GPConfig:
        """Build from a mapping (e.g. a YAML section); unknown keys raise ValueError."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown GP parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
