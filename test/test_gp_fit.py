"""Hyperparameter fit: recovery of known hyperparameters, bounds, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from lrmpc_ros.gp import fit_hyperparameters, make_kernel, nlml_and_grad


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


def _draws(kern, p, sn, m, n_draws, seed):
    """Exact draws (m, n_draws) from the GP with noise, inputs 0..m-1."""
    t = np.arange(m)
    K = kern(np.abs(t[:, None] - t[None, :]).astype(float), p) + sn * sn * np.eye(m)
    L = np.linalg.cholesky(K)
    return t, L @ np.random.default_rng(seed).standard_normal((m, n_draws))


SE_BOUNDS = np.array([[1e-2, 1e3], [1.0, 1e3], [1e-3, 1e2]])


@pytest.mark.parametrize("seed", [0, 1])
def test_se_fit_recovers_known_hyperparameters(seed):
    """40 independent windows of 64 samples: h, lambda within 10 %, sigma_n within 15 %."""
    kern = make_kernel("se")
    true = np.array([30.0, 6.0, 0.5])
    t, Y = _draws(kern, true[:2], true[2], 64, 40, seed)
    out = fit_hyperparameters(
        kern, [(t, Y)], np.array([5.0, 20.0, 2.0]), SE_BOUNDS, n_restarts=2, seed=0
    )
    assert out.success
    np.testing.assert_allclose(out.theta[:2], true[:2], rtol=0.10)
    np.testing.assert_allclose(out.theta[2], true[2], rtol=0.15)
    # the optimum is a stationary point of the likelihood (gradient ~ 0 in log space)
    _, g = nlml_and_grad(np.log(out.theta), kern, [(t, Y)])
    assert np.max(np.abs(g)) < 1e-2 * len(t) * Y.shape[1]


def test_harmonic_fit_recovers_amplitudes():
    """SE + cosines at 6 and 12 f0 (dq ripple): a6, a12 within 15 %, h, sigma_n 20 %."""
    kern = make_kernel("harmonic", orders=(6, 12), envelope=False)
    true = np.array([10.0, 8.0, 100.0, 40.0, 0.5])
    t, Y = _draws(kern, true[:-1], true[-1], 48, 60, 3)
    bounds = np.array([[1e-2, 1e3], [1.0, 1e3], [1e-3, 1e3], [1e-3, 1e3], [1e-3, 1e2]])
    out = fit_hyperparameters(
        kern, [(t, Y)], np.array([20.0, 8.0, 20.0, 20.0, 0.1]), bounds, n_restarts=2, seed=0
    )
    assert out.success
    np.testing.assert_allclose(out.theta[2:4], true[2:4], rtol=0.15)
    np.testing.assert_allclose(out.theta[0], true[0], rtol=0.20)
    np.testing.assert_allclose(out.theta[4], true[4], rtol=0.20)


def test_fit_respects_bounds_and_is_deterministic():
    kern = make_kernel("se")
    t, Y = _draws(kern, np.array([30.0, 6.0]), 0.5, 48, 1, 5)
    bounds = np.array([[1.0, 10.0], [1.0, 3.0], [1.0, 2.0]])  # truth outside the box
    a = fit_hyperparameters(kern, [(t, Y)], np.array([5.0, 2.0, 1.5]), bounds, seed=11)
    b = fit_hyperparameters(kern, [(t, Y)], np.array([5.0, 2.0, 1.5]), bounds, seed=11)
    assert a.success
    assert np.all(a.theta >= bounds[:, 0]) and np.all(a.theta <= bounds[:, 1])
    assert np.array_equal(a.theta, b.theta) and a.nlml == b.nlml
    assert a.theta[1] == pytest.approx(3.0) and a.theta[0] == pytest.approx(10.0)


def test_fit_of_constant_data_does_not_fail():
    kern = make_kernel("se")
    t = np.arange(48)
    out = fit_hyperparameters(
        kern, [(t, np.zeros((48, 1)))], np.array([50.0, 8.0, 0.1]), SE_BOUNDS, seed=0
    )
    assert out.success and np.isfinite(out.theta).all()
    # no signal: the amplitude and noise go to their lower bounds
    assert out.theta[0] == pytest.approx(SE_BOUNDS[0, 0], rel=1e-6)
    assert out.theta[2] == pytest.approx(SE_BOUNDS[2, 0], rel=1e-6)


def test_fit_rejects_bad_inputs():
    kern = make_kernel("se")
    with pytest.raises(ValueError, match="integer"):
        nlml_and_grad(np.zeros(3), kern, [(np.array([0.0, 0.5]), np.zeros(2))])
    with pytest.raises(ValueError, match="distinct"):
        nlml_and_grad(np.zeros(3), kern, [(np.array([0, 0]), np.zeros(2))])
