"""The GP load-current estimator: one step of the paper's use of the GP (Algorithm 1, step 2).

At every control step the estimator takes the measured load current ``w_1 = i_o =
[i_od, i_oq]`` [A] at time index ``k`` and returns the posterior (eq. (posteriorfun))
for ``k+1..k+H``, one independent GP per axis with the time index as input, with the
chi-square radius and Delta mu of the learned set W-hat(k) (eq. (distsethat))::

    est = GPLoadEstimator(GPConfig(window=48, horizon=6))
    pred = est.make_step(k, i_o)          # = est.update(k, i_o); est.predict()
    w_hat_half_width = pred.half_width   # (H, 2): radius + dmu

:meth:`GPLoadEstimator.make_step` composes the parts, one module each: read the sample
(:mod:`.samples`), store it in the sliding window (:mod:`.window`), score it against
the previous prediction and restart the window at a change point
(:mod:`.prediction_history`), adopt / start hyperparameter fits at deterministic steps
(:mod:`.refit`), evaluate the posterior of the window from the precomputed tables
(:mod:`.window_posterior`, :mod:`.tables`), update Delta mu.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.stats import chi2

from .config import GPConfig
from .prediction import AXES, GPHyperparameters, GPPrediction, readonly
from .prediction_history import PredictionHistory
from .refit import RefitScheduler
from .samples import out_of_range, parse_sample, parse_time_index
from .tables import build_tables
from .window import SampleWindow
from .window_posterior import WindowPredictor
from .workers import make_executor

__all__ = ["GPLoadEstimator"]


def _as_config(config: GPConfig | Mapping[str, Any] | None) -> GPConfig:
    if config is None:
        return GPConfig()
    if isinstance(config, GPConfig):
        return config
    if isinstance(config, Mapping):
        return GPConfig.from_dict(config)
    raise ValueError(f"config must be a GPConfig or a mapping, got {type(config).__name__}")


class GPLoadEstimator:
    """Sliding-window GP predictor of the dq load current (ROS-free, one per DG).

    Parameters
    ----------
    config : :class:`GPConfig` or a mapping for :meth:`GPConfig.from_dict`
        (None: defaults).

    Methods
    -------
    update(k, i_o) : ingest the sample ``i_o = (i_od, i_oq)`` [A] taken at integer
        time index ``k`` and compute the prediction; returns True if the sample was
        accepted. Never raises.
    predict() : the :class:`GPPrediction` for offsets 1..H after the last sample.
    step(k, i_o) : ``update`` then ``predict``.
    close() : stop the refit worker (also via ``with GPLoadEstimator(...) as est``);
        later updates keep the hyperparameters in use.
    """

    def __init__(self, config: GPConfig | Mapping[str, Any] | None = None) -> None:
        cfg = _as_config(config)
        self.config = cfg
        kernel = cfg.build_kernel()
        self._q = float(chi2.ppf(cfg.confidence, cfg.chi2_dof))
        self._predictor = WindowPredictor(cfg, kernel, self._q)
        self._prior_mean = np.array(cfg.prior_mean, dtype=float)
        theta0 = cfg.theta0()
        initial_tables = build_tables(cfg, kernel, (theta0, theta0), self._q)
        self._initial_hyperparameters = initial_tables.hyperparameters
        executor = make_executor(cfg.refit_mode) if cfg.refit_interval > 0 else None
        self._refits = RefitScheduler(cfg, self._q, initial_tables, executor)
        self.last_error: str | None = None
        self.reset()

    # --- lifecycle ----------------------------------------------------------------------
    def reset(self, keep_hyperparameters: bool = False) -> None:
        """Forget all samples (and, unless asked to keep them, the fitted hyperparameters)."""
        cfg = self.config
        self._window = SampleWindow(
            cfg.window,
            max(cfg.window, cfg.n_fit),
            self._prior_mean,
            hold_bad_samples=cfg.bad_sample_policy == "hold",
        )
        self._history = PredictionHistory(cfg.n_dmu)
        self._refits.reset(keep_hyperparameters)
        self._pred = self._prior_prediction(bad=False)

    def close(self) -> None:
        """Shut the refit worker down (a pending fit is discarded)."""
        self._refits.close()

    def __enter__(self) -> GPLoadEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- public state -------------------------------------------------------------------
    @property
    def k_last(self) -> int | None:
        return self._window.k_last

    @property
    def hyperparameters(self) -> tuple[GPHyperparameters, GPHyperparameters]:
        return self._refits.tables.hyperparameters

    @property
    def fit_count(self) -> int:
        return self._refits.fit_count

    @property
    def fit_pending(self) -> bool:
        return self._refits.pending is not None

    @property
    def join_stats(self) -> dict[str, float]:
        """Late fits the control loop waited for: count and longest wait [s] (wall clock,
        diagnostics only)."""
        return self._refits.join_stats

    def window_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Copies of the prediction window: time indices (n,), values (n, 2), valid mask."""
        return self._window.data()

    # --- control-loop interface ---------------------------------------------------------
    def make_step(self, k: int, i_o: Any) -> GPPrediction:
        """Ingest the sample at ``k`` and return the prediction for ``k+1..k+H``."""
        self.update(k, i_o)
        return self._pred

    def predict(self) -> GPPrediction:
        """The prediction for offsets 1..H after the last sample (computed by update)."""
        return self._pred

    def update(self, k: int, i_o: Any) -> bool:
        """Ingest one sample; returns True if it was accepted. Never raises."""
        try:
            return self._update(k, i_o)
        except Exception as exc:  # noqa: BLE001 - last resort, the control loop must go on
            self.last_error = f"{type(exc).__name__}: {exc}"
            self._pred = self._fallback_prediction()
            return False

    # --- one step -----------------------------------------------------------------------
    def _update(self, k: Any, i_o: Any) -> bool:
        k = parse_time_index(k)
        if k is None or not self._window.follows(k):
            self._pred = replace(self._pred, bad_sample=True)
            return False
        x = parse_sample(i_o)
        bad = out_of_range(x, self.config.max_abs)
        if not self._window.advance_to(k):  # first sample or a gap: missing samples
            self._history.forget()
        x, valid = self._window.apply_bad_sample_policy(k, x, bad)
        usable = valid & ~bad
        innovation = self._history.score(x, usable)
        self._restart_at_change_point(k, innovation)
        self._window.push(k, x, valid, usable)
        message = self._refits.poll(k, self._window)
        if message:
            self.last_error = message
        any_bad = bool(bad.any())
        self._pred = self._predict(k, any_bad)
        return not any_bad

    def _restart_at_change_point(self, k: int, innovation: np.ndarray) -> None:
        """A sample beyond ``changepoint_sigma`` predicted standard deviations starts a
        new window on its axis (the old regime is no longer used for the prediction)."""
        threshold = self.config.changepoint_sigma
        if threshold is None:
            return
        for a in range(AXES):
            if innovation[a] > threshold:
                self._window.restart(a, k)

    def _predict(self, k: int, bad: bool) -> GPPrediction:
        cfg, refits = self.config, self._refits
        post = self._predictor.predict(self._window, refits.tables, k)
        dmu, revision, resid = self._history.record(post.mean, post.var)
        n_min = cfg.n_min_valid
        valid = (
            (not post.stale)
            and post.n_samples[0] >= n_min
            and post.n_samples[1] >= n_min
            and (refits.fitted or cfg.refit_interval == 0)
        )
        return GPPrediction(
            k=k,
            mean=post.mean,
            var=post.var,
            radius=post.radius,
            dmu=dmu,
            dmu_revision=revision,
            resid=resid,
            innovation=self._history.innovation,
            valid=valid,
            stale=post.stale,
            fitted=refits.fitted,
            fit_failed=refits.fit_failed,
            bad_sample=bad,
            fast_path=post.fast_path,
            n_samples=post.n_samples,
            fit_count=refits.fit_count,
            hyperparameters=refits.tables.hyperparameters,
        )

    # --- predictions without a posterior ------------------------------------------------
    def _prior_prediction(self, bad: bool) -> GPPrediction:
        """The last valid value (or ``prior_mean``) with the prior variance: stale."""
        refits = self._refits
        tables = refits.tables
        H = self.config.horizon
        mean = readonly(np.tile(self._window.last_valid, (H, 1)))
        var = readonly(np.tile(tables.prior_var, (H, 1)))
        zeros = readonly(np.zeros(AXES))
        return GPPrediction(
            k=self._window.k_last,
            mean=mean,
            var=var,
            radius=readonly(np.sqrt(self._q * var)),
            dmu=zeros,
            dmu_revision=zeros,
            resid=zeros,
            innovation=zeros,
            valid=False,
            stale=True,
            fitted=refits.fitted,
            fit_failed=refits.fit_failed,
            bad_sample=bad,
            fast_path=False,
            n_samples=(0, 0),
            fit_count=refits.fit_count,
            hyperparameters=tables.hyperparameters,
        )

    def _fallback_prediction(self) -> GPPrediction:
        """After an internal error: the prior prediction, or zeros if even that fails."""
        try:
            if not np.isfinite(self._window.last_valid).all():
                self._window.last_valid = self._prior_mean.copy()
            return self._prior_prediction(bad=True)
        except Exception:  # noqa: BLE001
            z = readonly(np.zeros((self.config.horizon, AXES)))
            zeros = readonly(np.zeros(AXES))
            return GPPrediction(
                k=None,
                mean=z,
                var=z,
                radius=z,
                dmu=zeros,
                dmu_revision=zeros,
                resid=zeros,
                innovation=zeros,
                valid=False,
                stale=True,
                fitted=False,
                fit_failed=True,
                bad_sample=True,
                fast_path=False,
                n_samples=(0, 0),
                fit_count=0,
                hyperparameters=self._initial_hyperparameters,
            )
