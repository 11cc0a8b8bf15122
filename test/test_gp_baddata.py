"""Bad data in the control loop: NaN/inf, out-of-range, wrong shapes, time jumps, constant
signals, start-up, failed fits. update/predict never raise and never return NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import lrmpc_ros.gp.refit_job as refit_job
from lrmpc_ros.gp import GPConfig, GPLoadEstimator, make_kernel, posterior
from lrmpc_ros.gp.fit import FitOutcome
from lrmpc_ros.gp.synthetic import switching_scenario


@pytest.fixture(autouse=True, scope="module")
def _single_threaded_blas():
    """Small matrices: a multi-threaded BLAS only adds contention on the shared CI cores
    (results are identical, see test_gp_estimator::test_blas_thread_count_does_not_matter)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(1):
        yield


Y, _ = switching_scenario(n_steps=600)
N = 48


def _finite(p):
    return all(
        np.isfinite(getattr(p, f)).all()
        for f in ("mean", "var", "radius", "dmu", "dmu_revision", "resid", "innovation")
    )


def _fixed(**kw):
    return GPConfig(refit_interval=0, h=200.0, lengthscale=4.0, **kw)


def test_prior_before_any_sample():
    est = GPLoadEstimator(_fixed(prior_mean=(400.0, -10.0)))
    p = est.predict()
    assert p.k is None and not p.valid and p.stale and p.n_samples == (0, 0)
    np.testing.assert_array_equal(p.mean, np.tile([400.0, -10.0], (6, 1)))
    # prior variance c(0) + sigma_n^2
    np.testing.assert_allclose(p.var, 200.0**2 + 0.1**2, rtol=1e-14)
    assert _finite(p)


def test_fewer_samples_than_window_uses_the_available_ones():
    est = GPLoadEstimator(_fixed())
    p = est.make_step(0, Y[0])
    np.testing.assert_allclose(p.mean, np.tile(Y[0], (6, 1)), rtol=1e-12)  # one sample
    assert p.n_samples == (1, 1) and not p.valid and not p.stale and not p.fast_path
    kern = make_kernel("se")
    for k in range(1, N):
        p = est.make_step(k, Y[k])
        assert p.n_samples == (k + 1, k + 1) and p.valid == (k == N - 1)
        assert p.fast_path == (k == N - 1)
        if k in (5, 20):
            mu, var = posterior(
                kern,
                np.array([200.0, 4.0]),
                0.1,
                np.arange(k + 1),
                Y[: k + 1, 0],
                np.arange(k + 1, k + 7),
            )
            np.testing.assert_allclose(p.mean[:, 0], mu, rtol=1e-9)
            np.testing.assert_allclose(p.var[:, 0], var, rtol=1e-8)


def test_min_valid_samples_controls_validity():
    est = GPLoadEstimator(_fixed(min_valid_samples=10))
    for k in range(10):
        p = est.make_step(k, Y[k])
    assert p.valid and not p.fast_path and p.n_samples == (10, 10)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e300])
def test_bad_sample_is_skipped_and_flagged(bad):
    est = GPLoadEstimator(_fixed())
    for k in range(100):
        est.make_step(k, Y[k])
    ok = est.update(100, (bad, Y[100, 1]))
    p = est.predict()
    assert ok is False and p.bad_sample and not p.fast_path and _finite(p)
    assert p.n_samples == (N - 1, N) and not p.valid  # d axis misses one sample
    # the d axis conditions on the 47 valid samples: the exact GP on them
    t, Yw, M = est.window_data()
    assert not M[-1, 0] and M[:, 1].all()
    kern = make_kernel("se")
    mu, var = posterior(
        kern, np.array([200.0, 4.0]), 0.1, t[M[:, 0]], Yw[M[:, 0], 0], 100 + np.arange(1, 7)
    )
    np.testing.assert_allclose(p.mean[:, 0], mu, rtol=1e-9)
    np.testing.assert_allclose(p.var[:, 0], var, rtol=1e-8)
    # q axis untouched: still the fast-path numbers
    ref = GPLoadEstimator(_fixed())
    for k in range(101):
        pr = ref.make_step(k, Y[k])
    np.testing.assert_allclose(p.mean[:, 1], pr.mean[:, 1], rtol=1e-12)
    # after a full window of good samples the fast path is back
    for k in range(101, 101 + N):
        p = est.make_step(k, Y[k])
    assert p.fast_path and p.valid and not p.bad_sample


def test_hold_policy_keeps_the_fast_path():
    est = GPLoadEstimator(_fixed(bad_sample_policy="hold"))
    for k in range(100):
        est.make_step(k, Y[k])
    p = est.make_step(100, (np.nan, np.nan))
    assert p.bad_sample and p.fast_path and p.valid and _finite(p)
    _, Yw, M = est.window_data()
    assert M.all() and np.array_equal(Yw[-1], Y[99])  # the last valid sample held


@pytest.mark.parametrize(
    "sample",
    [None, "abc", (1.0,), (1.0, 2.0, 3.0), [[1.0, 2.0, 3.0]], object(), {"d": 1.0}, (1.0, "x")],
)
def test_malformed_samples_never_raise(sample):
    est = GPLoadEstimator(_fixed())
    for k in range(60):
        est.make_step(k, Y[k])
    p = est.make_step(60, sample)
    assert p.bad_sample and _finite(p)
    p = est.make_step(61, Y[61])
    assert not p.bad_sample and _finite(p)


def test_integer_like_time_indices():
    est = GPLoadEstimator(_fixed())
    assert est.update(np.int64(10**15), Y[0]) and est.k_last == 10**15
    assert est.update(10**15 + 1.0, Y[1]) and est.k_last == 10**15 + 1
    assert est.update("1000000000000002", Y[2]) and est.k_last == 10**15 + 2
    assert est.update(10**20, Y[3]) and est.k_last == 10**20  # exact, no float rounding


def test_not_valid_before_the_first_fit():
    est = GPLoadEstimator(GPConfig(refit_mode="sync", refit_interval=100, refit_latency=20))
    for k in range(N + 20):
        p = est.make_step(k, Y[k])
        assert p.valid == (k >= N - 1 + 20) and p.fitted == (k >= N - 1 + 20)


def test_column_vector_sample_is_accepted():
    est = GPLoadEstimator(_fixed())
    p = est.make_step(0, np.array([[400.0], [-20.0]]))
    assert not p.bad_sample
    np.testing.assert_allclose(p.mean[0], [400.0, -20.0])


@pytest.mark.parametrize("k", [None, "x", 2.5, float("nan"), float("inf"), True, 59, 10])
def test_bad_or_repeated_time_index_is_rejected(k):
    est = GPLoadEstimator(_fixed())
    for j in range(60):
        before = est.make_step(j, Y[j])
    ok = est.update(k, Y[60])
    p = est.predict()
    assert ok is False and p.bad_sample and est.k_last == 59
    np.testing.assert_array_equal(p.mean, before.mean)  # state unchanged
    p = est.make_step(60, Y[60])
    assert not p.bad_sample and p.fast_path


def test_gap_in_time_index_is_missing_data():
    est = GPLoadEstimator(_fixed())
    for k in range(60):
        est.make_step(k, Y[k])
    p = est.make_step(65, Y[65])  # samples 60..64 lost
    assert p.n_samples == (N - 5, N - 5) and not p.fast_path and _finite(p)
    t, Yw, M = est.window_data()
    assert t[-1] == 65 and not M[-6:-1].any()
    kern = make_kernel("se")
    mu, _ = posterior(
        kern, np.array([200.0, 4.0]), 0.1, t[M[:, 0]], Yw[M[:, 0], 0], 65 + np.arange(1, 7)
    )
    np.testing.assert_allclose(p.mean[:, 0], mu, rtol=1e-9)
    p = est.make_step(10_000, Y[66])  # a gap longer than the window
    assert p.n_samples == (1, 1) and _finite(p)
    np.testing.assert_allclose(p.mean, np.tile(Y[66], (6, 1)), rtol=1e-12)


def test_long_outage_holds_the_last_value_and_flags_stale():
    est = GPLoadEstimator(_fixed())
    for k in range(60):
        est.make_step(k, Y[k])
    for k in range(60, 60 + N + 5):
        p = est.make_step(k, (np.nan, Y[k, 1]))
    assert p.stale and not p.valid and p.n_samples == (0, N) and _finite(p)
    np.testing.assert_array_equal(p.mean[:, 0], Y[59, 0])
    np.testing.assert_allclose(p.var[:, 0], 200.0**2 + 0.1**2)


@pytest.mark.parametrize("kernel", ["se", "harmonic"])
@pytest.mark.parametrize("mean", ["constant", "window"])
def test_constant_signal_predicts_the_constant_and_fits(kernel, mean):
    cfg = GPConfig(
        kernel=kernel, mean=mean, refit_mode="sync", refit_interval=100, refit_latency=10
    )
    est = GPLoadEstimator(cfg)
    for k in range(300):
        p = est.make_step(k, (412.3, -0.1))
    assert p.fitted and not p.fit_failed and p.valid and _finite(p)
    assert np.all(p.mean == np.array([412.3, -0.1]))  # exactly (reference = newest sample)
    assert np.all(p.dmu == 0.0) and np.all(p.resid == 0.0)
    assert np.all(p.var > 0.0)


def test_zero_mean_constant_signal_does_not_fail():
    est = GPLoadEstimator(
        GPConfig(mean="zero", refit_mode="sync", refit_interval=100, refit_latency=10)
    )
    for k in range(300):
        p = est.make_step(k, (412.3, 0.0))
    assert p.fitted and not p.fit_failed and _finite(p)
    # the zero-mean prior shrinks towards 0: close to, not exactly, the constant
    np.testing.assert_allclose(p.mean, np.tile([412.3, 0.0], (6, 1)), rtol=1e-4, atol=1e-9)


def test_failed_fit_keeps_last_good_hyperparameters(monkeypatch):
    cfg = GPConfig(refit_mode="sync", refit_interval=100, refit_latency=10)
    est = GPLoadEstimator(cfg)
    for k in range(100):
        p = est.make_step(k, Y[k])
    good = p.hyperparameters
    assert p.fitted and p.fit_count == 1

    def failing(*a, **kw):
        return FitOutcome(np.asarray(a[2]), math.inf, False, 0, "forced")

    monkeypatch.setattr(refit_job, "fit_hyperparameters", failing)
    for k in range(100, 200):
        p = est.make_step(k, Y[k])
    assert p.fit_failed and p.fitted and p.fit_count == 1 and p.hyperparameters == good
    assert p.valid and _finite(p) and "forced" in est.last_error

    def raising(*a, **kw):
        raise RuntimeError("boom")

    monkeypatch.setattr(refit_job, "fit_hyperparameters", raising)
    for k in range(200, 300):
        p = est.make_step(k, Y[k])
    assert p.fit_failed and p.hyperparameters == good and _finite(p)
    monkeypatch.undo()
    for k in range(300, 400):
        p = est.make_step(k, Y[k])
    assert not p.fit_failed and p.fit_count == 2


def test_internal_error_is_caught(monkeypatch):
    est = GPLoadEstimator(_fixed())
    for k in range(60):
        est.make_step(k, Y[k])

    def broken(*a, **kw):
        raise ZeroDivisionError("internal")

    monkeypatch.setattr(est, "_predict", broken)
    p = est.make_step(60, Y[60])
    assert not p.valid and p.bad_sample and _finite(p) and "internal" in est.last_error


_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.just(1e308), st.floats(-1e3, 1e3)
)
_samples = st.one_of(
    st.tuples(_values, _values), st.none(), st.text(max_size=3), st.lists(_values, max_size=3)
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.tuples(st.integers(-2, 60), _samples), min_size=1, max_size=80),
    st.sampled_from(["skip", "hold"]),
    st.sampled_from([None, 3.0]),
    st.sampled_from(["constant", "window", "zero"]),
)
def test_fuzz_never_raises_never_nan(events, policy, changepoint, mean):
    est = GPLoadEstimator(
        GPConfig(
            refit_mode="sync",
            refit_interval=20,
            refit_latency=3,
            window=8,
            n_restarts=0,
            max_iter=20,
            mean=mean,
            bad_sample_policy=policy,
            changepoint_sigma=changepoint,
        )
    )
    k = 0
    for dk, sample in events:
        k += dk
        p = est.make_step(k, sample)
        assert _finite(p)
        assert p.mean.shape == (6, 2)
    assert est.last_error is None or est.last_error.startswith("refit")


@pytest.mark.parametrize("mean", ["constant", "zero", "window"])
@pytest.mark.parametrize("kernel", ["se", "harmonic"])
def test_missing_samples_equal_exact_gp_on_the_valid_ones(mean, kernel):
    """1..10 missing samples anywhere in the window (the newest included): the downdate
    of the precomputed predictor ('constant', 'zero'; up to n/8 missing) or the direct
    computation equals the exact GP on the valid samples."""
    cfg = GPConfig(
        kernel=kernel,
        mean=mean,
        refit_interval=0,
        h=100.0,
        lengthscale=4.0,
        sigma_n=2.0,
        harmonic_amplitude=100.0,
        envelope_lengthscale=100.0,
    )
    kern = make_kernel(kernel)
    th = cfg.theta0()
    rng = np.random.default_rng(5)
    est = GPLoadEstimator(cfg)
    for k in range(100):
        est.make_step(k, Y[k])
    k = 100
    for n_miss in (1, 2, 3, 6, 10):
        for j in range(N):  # refill the window
            est.make_step(k + j, Y[k + j])
        k += N
        drop = set(rng.choice(N, size=n_miss, replace=False).tolist()) | (
            {N - 1} if n_miss == 3 else set()
        )
        for j in range(N):
            kk = k + j
            p = est.make_step(kk, (np.nan, Y[kk, 1]) if j in drop else Y[kk])
        t, Yw, M = est.window_data()
        assert int((~M[:, 0]).sum()) == len(drop) and M[:, 1].all()
        sel = M[:, 0]
        mu, var = posterior(kern, th[:-1], th[-1], t[sel], Yw[sel, 0], p.k + p.offsets, mean=mean)
        scale = np.max(np.abs(Yw[sel, 0]))
        np.testing.assert_allclose(p.mean[:, 0], mu, rtol=1e-9, atol=1e-10 * scale)
        np.testing.assert_allclose(p.var[:, 0], var, rtol=1e-9)
        assert p.n_samples == (N - len(drop), N) and _finite(p)
        k += N
