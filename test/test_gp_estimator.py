"""GPLoadEstimator: API, fast path = direct computation, band coverage, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from lrmpc_ros.gp import GPConfig, GPLoadEstimator, GPPrediction, make_kernel, posterior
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


Q95_2 = chi2.ppf(0.95, 2)


@pytest.fixture(scope="module")
def scenario():
    y, clean = switching_scenario(n_steps=1200)
    return y


def _run(cfg, y, k0=0):
    with GPLoadEstimator(cfg) as est:
        return [est.make_step(k0 + k, y[k]) for k in range(len(y))]


# --- API --------------------------------------------------------------------------------
def test_prediction_fields_shapes_and_units(scenario):
    cfg = GPConfig(horizon=4, refit_mode="sync", refit_interval=100, refit_latency=10)
    preds = _run(cfg, scenario[:300])
    p = preds[-1]
    assert isinstance(p, GPPrediction)
    assert p.k == 299 and p.horizon == 4
    assert np.array_equal(p.offsets, [1, 2, 3, 4])
    for name in ("mean", "var", "radius"):
        a = getattr(p, name)
        assert a.shape == (4, 2) and np.isfinite(a).all()
        with pytest.raises(ValueError):
            a[0, 0] = 1.0  # read-only
    for name in ("dmu", "dmu_revision", "resid", "innovation"):
        assert getattr(p, name).shape == (2,)
    np.testing.assert_allclose(p.radius, np.sqrt(Q95_2 * p.var), rtol=1e-14)
    np.testing.assert_allclose(p.half_width, p.radius + p.dmu[None, :], rtol=1e-15)
    assert p.valid and not p.stale and p.fitted and not p.fit_failed and p.fast_path
    assert p.n_samples == (48, 48)
    assert p.fit_count == 3  # fits started at 47, 147, 247, adopted at +10
    hd, hq = p.hyperparameters
    assert hd.names == ("h", "lambda", "sigma_n") and hd.kernel == "se"
    assert hd["sigma_n"] >= cfg.sigma_n_bounds[0]
    assert set(hd.as_dict()) == {"h", "lambda", "sigma_n"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.valid = False


def test_step_is_update_then_predict(scenario):
    cfg = GPConfig(refit_mode="sync", refit_interval=100, refit_latency=5)
    a, b = GPLoadEstimator(cfg), GPLoadEstimator(cfg)
    for k in range(200):
        pa = a.make_step(k, scenario[k])
        assert b.update(k, scenario[k]) is True
        pb = b.predict()
        assert np.array_equal(pa.mean, pb.mean) and np.array_equal(pa.var, pb.var)
        assert b.predict() is pb  # predict() does not recompute


def test_one_step_prediction_of_harmonic_load_is_accurate(scenario):
    """Harmonic kernel on the synthetic 37.8 % THD load: one-step error ~ the noise."""
    cfg = GPConfig(kernel="harmonic", refit_mode="sync", refit_latency=200)
    preds = _run(cfg, scenario[:600])
    err = np.array([scenario[k + 1] - preds[k].mean[0] for k in range(300, 599)])
    rms = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(rms < 0.2), rms  # noise std 0.1 A
    hold = np.sqrt(np.mean(np.diff(scenario[300:600], axis=0) ** 2, axis=0))
    assert np.all(hold > 50.0)  # holding the last sample is 2-3 orders of magnitude worse
    z = np.array([p.innovation for p in preds[300:]])
    assert np.mean(z < 3.0) > 0.98


def test_switching_event_shows_in_the_innovation(scenario):
    cfg = GPConfig(kernel="harmonic", refit_mode="sync", refit_latency=200)
    preds = _run(cfg, scenario)
    z = np.array([p.innovation.max() for p in preds])
    assert z[600] > 100.0  # the event at step 600
    assert np.all(z[400:599] < 10.0)


# --- fast path == direct ----------------------------------------------------------------
def _check_against_posterior(est, p, kern, mean, tol_fn):
    t, Y, M = est.window_data()
    assert M.all() and t[-1] == p.k and p.fast_path
    for a in range(2):
        th = np.array(p.hyperparameters[a].values)
        mu, var = posterior(kern, th[:-1], th[-1], t, Y[:, a], p.k + p.offsets, mean=mean)
        rtol_mu, atol_mu, rtol_var = tol_fn(th, t, Y[:, a])
        np.testing.assert_allclose(p.mean[:, a], mu, rtol=rtol_mu, atol=atol_mu)
        np.testing.assert_allclose(p.var[:, a], var, rtol=rtol_var)


@pytest.mark.parametrize(
    "kernel,mean",
    [
        ("se", "constant"),
        ("se", "window"),
        ("se", "zero"),
        ("harmonic", "constant"),
        ("harmonic", "window"),
    ],
)
def test_fast_path_equals_direct_computation(scenario, kernel, mean):
    """Fixed, well-conditioned hyperparameters (cond(K) ~ 1e3..1e5): 1e-10 relative."""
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

    def tol(th, t, y):
        return 1e-10, 1e-10 * np.max(np.abs(y)), 1e-10

    with GPLoadEstimator(cfg) as est:
        for k in range(400):
            p = est.make_step(k, scenario[k])
            if k >= 60 and k % 37 == 0:
                _check_against_posterior(est, p, kern, mean, tol)


@pytest.mark.parametrize("kernel", ["se", "harmonic"])
def test_fast_path_equals_direct_with_fitted_hyperparameters(scenario, kernel):
    """Fitted hyperparameters make K ill-conditioned (sigma_n at 0.1 A under a 500 A
    process: cond ~ 1e8); both computations are then accurate to ~cond * eps only:
    the mean to 10 cond eps max|y - y_k|, the variance to 1e-8 relative."""
    cfg = GPConfig(kernel=kernel, refit_mode="sync", refit_interval=150, refit_latency=20)
    kern = make_kernel(kernel)
    eps = np.finfo(float).eps

    def tol(th, t, y):
        Kc = kern(np.abs(t[:, None] - t[None, :]).astype(float), th[:-1])
        Kc += th[-1] ** 2 * np.eye(len(t))
        cond = np.linalg.cond(Kc)
        return 1e-10, 10 * cond * eps * np.max(np.abs(y - y[-1])), 1e-8

    n = 0
    with GPLoadEstimator(cfg) as est:
        for k in range(700):
            p = est.make_step(k, scenario[k])
            if k >= 200 and k % 41 == 0:
                _check_against_posterior(est, p, kern, "constant", tol)
                n += 1
    assert n >= 10


# --- coverage on data from a known GP -----------------------------------------------------
def _stationary_draws(cfun, n, rng):
    """Two independent exact draws of a stationary GP on 0..n-1 (circulant embedding)."""
    m = 2 * n
    lags = np.minimum(np.arange(m), m - np.arange(m)).astype(float)
    lam = np.fft.fft(cfun(lags)).real
    assert lam.min() > -1e-9 * lam.max()  # the embedding is positive semi-definite
    z = rng.standard_normal(m) + 1j * rng.standard_normal(m)
    x = np.fft.fft(np.sqrt(np.clip(lam, 0.0, None) / m) * z)
    return np.column_stack([x.real[:n], x.imag[:n]])


def _coverage(preds, Y, h, n0):
    e = np.array([Y[k + h] - preds[k].mean[h - 1] for k in range(n0, len(Y) - h)])
    v = np.array([preds[k].var[h - 1] for k in range(n0, len(Y) - h)])
    r = np.array([preds[k].radius[h - 1] for k in range(n0, len(Y) - h)])
    ellipse = np.mean(np.sum(e * e / v, axis=1) <= Q95_2)
    box_axis = np.mean(np.abs(e) <= r, axis=0)
    return ellipse, box_axis


N_COV = 8000
TRUE = dict(h=3.0, lengthscale=5.0, sigma_n=0.3)


@pytest.fixture(scope="module")
def gp_data():
    kern = make_kernel("se")
    rng = np.random.default_rng(20240)
    f = _stationary_draws(lambda t: kern(t, np.array([TRUE["h"], TRUE["lengthscale"]])), N_COV, rng)
    return 400.0 + f + TRUE["sigma_n"] * rng.standard_normal((N_COV, 2))


def test_band_covers_95_percent_with_true_hyperparameters(gp_data):
    """2-dof chi-square ellipse (the set of eq. (distsethat)) covers 95 % +/- 2 %; each
    axis of the bounding box then covers 2 Phi(sqrt(5.99)) - 1 = 98.6 %."""
    cfg = GPConfig(window=32, refit_interval=0, sigma_n_bounds=(0.01, 10.0), **TRUE)
    preds = _run(cfg, gp_data)
    for h in (1, 6):
        ell, box = _coverage(preds, gp_data, h, 32)
        assert abs(ell - 0.95) <= 0.02, (h, ell)
        np.testing.assert_allclose(box, 0.9856, atol=0.015)
    # with chi2_dof=1 the radius is the per-axis 95 % interval (1.96 sigma)
    preds1 = _run(dataclasses.replace(cfg, chi2_dof=1), gp_data)
    _, box1 = _coverage(preds1, gp_data, 1, 32)
    np.testing.assert_allclose(box1, 0.95, atol=0.02)


def test_band_covers_95_percent_with_fitted_hyperparameters(gp_data):
    """Hyperparameters fitted every 800 steps (REML, 8 chunks of the window), starting
    from wrong values: the ellipse still covers 95 % +/- 2 % after the first fits."""
    cfg = GPConfig(
        window=32,
        refit_mode="sync",
        refit_interval=800,
        refit_latency=100,
        h=20.0,
        lengthscale=20.0,
        sigma_n=1.0,
        sigma_n_bounds=(0.01, 10.0),
    )
    preds = _run(cfg, gp_data)
    n0 = 1000
    assert preds[n0].fitted and not preds[-1].fit_failed
    for h in (1, 6):
        ell, _ = _coverage(preds, gp_data, h, n0)
        assert abs(ell - 0.95) <= 0.02, (h, ell)
    hp = preds[-1].hyperparameters[0]
    assert hp["lambda"] == pytest.approx(TRUE["lengthscale"], rel=0.2)
    assert hp["h"] == pytest.approx(TRUE["h"], rel=0.35)


# --- determinism ----------------------------------------------------------------------------
def _fingerprint(preds):
    out = []
    for p in preds:
        out.append(
            (
                p.k,
                p.mean.tobytes(),
                p.var.tobytes(),
                p.radius.tobytes(),
                p.dmu.tobytes(),
                p.dmu_revision.tobytes(),
                p.resid.tobytes(),
                p.innovation.tobytes(),
                p.valid,
                p.stale,
                p.fitted,
                p.fit_failed,
                p.bad_sample,
                p.fast_path,
                p.n_samples,
                p.fit_count,
                tuple(h.values for h in p.hyperparameters),
            )
        )
    return out


DET_CFG = dict(kernel="harmonic", refit_interval=150, refit_latency=30, n_restarts=1)


@pytest.fixture(scope="module")
def sync_reference(scenario):
    return _fingerprint(_run(GPConfig(refit_mode="sync", **DET_CFG), scenario[:700]))


def test_two_runs_are_identical(scenario, sync_reference):
    again = _fingerprint(_run(GPConfig(refit_mode="sync", **DET_CFG), scenario[:700]))
    assert again == sync_reference
    fits = {fp[15] for fp in sync_reference}
    assert len(fits) >= 4  # several fits adopted: the comparison covers refits


def test_threaded_refit_equals_synchronous(scenario, sync_reference):
    for _ in range(2):
        assert (
            _fingerprint(_run(GPConfig(refit_mode="thread", **DET_CFG), scenario[:700]))
            == sync_reference
        )


def test_process_refit_equals_synchronous(scenario, sync_reference):
    assert (
        _fingerprint(_run(GPConfig(refit_mode="process", **DET_CFG), scenario[:700]))
        == sync_reference
    )


def test_blas_thread_count_does_not_matter(scenario, sync_reference):
    """Bit-identical with 1 and 2 BLAS threads (the distributed run's processes may differ)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with threadpoolctl.threadpool_limits(2):
        again = _fingerprint(_run(GPConfig(refit_mode="sync", **DET_CFG), scenario[:700]))
    assert again == sync_reference


def test_adoption_happens_at_the_deterministic_step(scenario):
    cfg = GPConfig(refit_mode="thread", refit_interval=100, refit_latency=25)
    preds = _run(cfg, scenario[:400])
    changes = [k for k in range(1, 400) if preds[k].fit_count != preds[k - 1].fit_count]
    # first fit starts when the window is full (k = 47), then every 100 steps
    assert changes == [72, 172, 272, 372]


def test_time_origin_does_not_matter(scenario):
    cfg = GPConfig(refit_mode="sync", refit_interval=100, refit_latency=10)
    a = _run(cfg, scenario[:300], k0=0)
    b = _run(cfg, scenario[:300], k0=10**9)
    for pa, pb in zip(a, b, strict=True):
        assert np.array_equal(pa.mean, pb.mean) and np.array_equal(pa.var, pb.var)


def test_changepoint_reset_stops_the_se_overshoot(scenario):
    """After the switching event (step 600) the plain SE predictor rings (errors of
    ~1 kA); with changepoint_sigma the window restarts at the event."""

    def worst(cfg):
        preds = _run(cfg, scenario[:800])
        return preds, max(np.abs(scenario[k + 1] - preds[k].mean[0]).max() for k in range(598, 700))

    base = dict(refit_mode="sync", refit_latency=100)
    _, plain = worst(GPConfig(**base))
    preds, reset = worst(GPConfig(changepoint_sigma=10.0, **base))
    assert plain > 800.0 and reset < 250.0, (plain, reset)
    assert preds[600].n_samples == (1, 1)  # the event sample starts the new window
    np.testing.assert_allclose(preds[600].mean, np.tile(scenario[600], (6, 1)), rtol=1e-12)
    assert preds[600 + 47].fast_path and preds[600 + 47].n_samples == (48, 48)
    # no false alarms in the steady state before the event
    assert all(p.n_samples == (48, 48) for p in preds[200:600])


def test_shared_hyperparameters(scenario):
    cfg = GPConfig(kernel="harmonic", share_hyperparameters=True, refit_mode="sync")
    p = _run(cfg, scenario[:500])[-1]
    assert p.fitted and p.hyperparameters[0].values == p.hyperparameters[1].values
    assert math.isfinite(p.mean.sum())


def test_closing_a_process_refit_leaves_no_worker_within_seconds(scenario):
    """close() returns within seconds and the refit worker process is gone, idle or
    mid-fit: one still busy after WORKER_EXIT_S is terminated, not waited for."""
    import time

    for n in (5, 130):  # before any fit, and with a fit submitted
        est = GPLoadEstimator(GPConfig(refit_mode="process", **DET_CFG))
        for k, i_o in enumerate(scenario[:n]):
            est.make_step(k, i_o)
        workers = [est._refits._executor.process]
        assert workers
        t0 = time.monotonic()
        est.close()
        assert time.monotonic() - t0 < 10.0
        assert not any(p.is_alive() for p in workers)
