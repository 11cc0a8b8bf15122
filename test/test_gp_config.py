"""GPConfig: defaults, validation (ValueError naming the argument), from_dict."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lrmpc_ros.gp import GPConfig, GPLoadEstimator


def test_defaults():
    c = GPConfig()
    assert c.window == 48 and c.horizon == 6 and c.kernel == "se" and c.mean == "constant"
    assert c.sigma_n == 0.1 and c.sigma_n_bounds[0] == 0.1  # 0.01 A^2 sensor noise, floor
    assert c.refit_interval == 400 and c.refit_latency == 400 and c.refit_mode == "thread"
    assert c.n_fit == 384 and c.n_min_fit == 48 and c.n_dmu == 48 and c.n_min_valid == 48
    assert c.confidence == 0.95 and c.chi2_dof == 2
    np.testing.assert_array_equal(c.theta0(), [50.0, 8.0, 0.1])
    h = GPConfig(kernel="harmonic")
    assert h.theta0().shape == (6,) and h.theta_bounds().shape == (6, 2)
    assert GPConfig(kernel="harmonic", envelope=False).theta0().shape == (5,)


def test_from_dict_roundtrip_and_unknown_keys():
    c = GPConfig.from_dict(
        {"window": 32, "h_bounds": [1.0, 10.0], "h": 5.0, "harmonic_orders": [6]}
    )
    assert c.h_bounds == (1.0, 10.0) and c.harmonic_orders == (6,)
    assert GPConfig.from_dict(c.to_dict()) == c
    assert GPConfig.from_dict(None) == GPConfig()
    with pytest.raises(ValueError, match=r"unknown GP parameter\(s\) \['foo', 'windw'\]"):
        GPConfig.from_dict({"windw": 3, "foo": 1})


def test_estimator_accepts_a_mapping():
    est = GPLoadEstimator({"window": 16, "refit_interval": 0})
    assert est.config.window == 16
    with pytest.raises(ValueError, match="unknown GP parameter"):
        GPLoadEstimator({"bogus": 1})
    with pytest.raises(ValueError, match="config"):
        GPLoadEstimator(42)


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"window": 1}, "window"),
        ({"window": 4.0}, "window"),
        ({"window": True}, "window"),
        ({"horizon": 0}, "horizon"),
        ({"kernel": "rbf"}, "kernel"),
        ({"mean": "median"}, "mean"),
        ({"noisy_prediction": 1}, "noisy_prediction"),
        ({"confidence": 1.0}, "confidence"),
        ({"confidence": 0.0}, "confidence"),
        ({"chi2_dof": 0}, "chi2_dof"),
        ({"h": -1.0}, "h"),
        ({"h": float("nan")}, "h"),
        ({"h": 5000.0}, "h=5000.0 must lie within h_bounds"),
        ({"h_bounds": (10.0, 1.0)}, "h_bounds must be ordered"),
        ({"h_bounds": (0.0, 1.0), "h": 0.5}, "h_bounds"),
        ({"h_bounds": 3.0}, "h_bounds must be a pair"),
        ({"lengthscale_bounds": (1.0, float("inf"))}, "lengthscale_bounds"),
        ({"sigma_n": 0.05}, "sigma_n=0.05 must lie within sigma_n_bounds"),
        ({"harmonic_orders": ()}, "harmonic_orders"),
        ({"harmonic_orders": (6, 0)}, "harmonic_orders"),
        ({"harmonic_orders": 6}, "harmonic_orders"),
        ({"kernel": "harmonic", "harmonic_orders": (6, 40)}, "Nyquist"),
        ({"f_0": 0.0}, "f_0"),
        ({"T_s": -1.0}, "T_s"),
        ({"refit_interval": -1}, "refit_interval"),
        ({"refit_latency": 401}, "refit_latency"),
        ({"refit_mode": "async"}, "refit_mode"),
        ({"fit_window": 1}, "fit_window"),
        ({"min_fit_samples": 1}, "min_fit_samples"),
        ({"fit_window": 10, "min_fit_samples": 11}, "min_fit_samples"),
        ({"n_restarts": -1}, "n_restarts"),
        ({"max_iter": 0}, "max_iter"),
        ({"seed": -3}, "seed"),
        ({"bad_sample_policy": "drop"}, "bad_sample_policy"),
        ({"max_abs": 0.0}, "max_abs"),
        ({"dmu_window": 0}, "dmu_window"),
        ({"min_valid_samples": 49}, "min_valid_samples"),
        ({"prior_mean": (1.0,)}, "prior_mean"),
        ({"prior_mean": (1.0, float("nan"))}, "prior_mean"),
        ({"prior_mean": "ab"}, "prior_mean"),
        ({"changepoint_sigma": 0.0}, "changepoint_sigma"),
    ],
)
def test_validation_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GPConfig(**kwargs)


def test_replace_revalidates():
    c = GPConfig()
    with pytest.raises(ValueError, match="window"):
        dataclasses.replace(c, window=0)
    assert dataclasses.replace(c, window=32).n_fit == 256  # derived defaults follow


def test_harmonic_orders_above_nyquist_allowed_for_se():
    assert GPConfig(kernel="se", harmonic_orders=(6, 40)).kernel == "se"


def test_harmonic_kernel_frequencies_follow_f_0_and_T_s():
    """order * f_0 * T_s cycles per sample: 6 * 50 Hz * 100 us = 0.03, 12 * ... = 0.06."""
    k = GPConfig(kernel="harmonic", f_0=50.0, T_s=100e-6).build_kernel()
    assert k.freqs == pytest.approx((0.03, 0.06), rel=1e-15)
    assert k.orders == (6, 12) and k.envelope
    default = GPConfig(kernel="harmonic").build_kernel()  # 60 Hz, 250 us
    assert default.freqs == pytest.approx((0.09, 0.18), rel=1e-15)
    assert GPConfig().build_kernel().name == "se"


def test_shipped_settings_fit_in_a_worker_process_and_cover_the_preview():
    """config/gp_estimator.yaml: fits never in a thread of the estimator's (in-process:
    the controller's) process, and the horizon reaches k+N+1 from an estimate of k-1."""
    from lrmpc_ros.common.config_paths import config_dir
    from lrmpc_ros.common.params_file import node_parameters
    from lrmpc_ros.control.tube_controller import TubeControllerConfig

    settings = node_parameters(config_dir() / "gp_estimator.yaml", "gp_estimator", "/dg1")
    cfg = GPConfig.from_dict(settings)
    assert cfg.refit_mode == "process"
    assert cfg.horizon == TubeControllerConfig().horizon + 2
    assert cfg.n_restarts == 0 and cfg.refit_latency < cfg.refit_interval
