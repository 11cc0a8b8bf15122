"""GP numerics against scikit-learn and independent references (lrmpc_ros.gp.fit, .kernels)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, DotProduct, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from lrmpc_ros.gp import (
    HarmonicKernel,
    SEKernel,
    gp_weights,
    make_kernel,
    nlml_and_grad,
    posterior,
    robust_cholesky,
)

N = 48
H = 6
T_TRAIN = np.arange(-N + 1, 1)
T_TEST = np.arange(1, H + 1)


def _signal(seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(N)
    return 400.0 + 150.0 * np.cos(2 * np.pi * 0.09 * t + 0.3) + 3.0 * rng.standard_normal(N)


def _sk_se(h, lam, sn, noisy):
    k = C(h * h, "fixed") * RBF(length_scale=lam / math.sqrt(2.0), length_scale_bounds="fixed")
    if noisy:  # WhiteKernel: the predictive variance includes the noise
        return GaussianProcessRegressor(
            k + WhiteKernel(sn * sn, "fixed"), alpha=0.0, optimizer=None, normalize_y=False
        )
    return GaussianProcessRegressor(k, alpha=sn * sn, optimizer=None, normalize_y=False)


@pytest.mark.parametrize("noisy", [True, False])
@pytest.mark.parametrize("h,lam,sn", [(150.0, 4.0, 0.5), (30.0, 12.0, 0.1), (5.0, 1.5, 2.0)])
def test_se_posterior_equals_sklearn(noisy, h, lam, sn):
    y = _signal()
    ym = y - y.mean()  # 'window' mean: centred data, mean added back
    gpr = _sk_se(h, lam, sn, noisy).fit(T_TRAIN[:, None].astype(float), ym)
    mu_sk, std_sk = gpr.predict(T_TEST[:, None].astype(float), return_std=True)
    mu_sk = mu_sk + y.mean()
    p = np.array([h, lam])
    mu, var = posterior(SEKernel(), p, sn, T_TRAIN, y, T_TEST, mean="window", noisy=noisy)
    np.testing.assert_allclose(mu, mu_sk, rtol=1e-8)
    np.testing.assert_allclose(var, std_sk**2, rtol=1e-8)
    # the weight form used by the estimator (ref = newest sample)
    W, v2 = gp_weights(SEKernel(), p, sn, T_TRAIN, T_TEST, mean="window", noisy=noisy)
    np.testing.assert_allclose(y[-1] + W @ (y - y[-1]), mu_sk, rtol=1e-8)
    np.testing.assert_allclose(v2, std_sk**2, rtol=1e-8)


def test_se_zero_mean_equals_sklearn():
    y = _signal(2)
    gpr = _sk_se(200.0, 5.0, 0.3, True).fit(T_TRAIN[:, None].astype(float), y)
    mu_sk, std_sk = gpr.predict(T_TEST[:, None].astype(float), return_std=True)
    mu, var = posterior(SEKernel(), np.array([200.0, 5.0]), 0.3, T_TRAIN, y, T_TEST, mean="zero")
    np.testing.assert_allclose(mu, mu_sk, rtol=1e-8)
    np.testing.assert_allclose(var, std_sk**2, rtol=1e-8)
    W, v2 = gp_weights(SEKernel(), np.array([200.0, 5.0]), 0.3, T_TRAIN, T_TEST, mean="zero")
    np.testing.assert_allclose(W @ y, mu_sk, rtol=1e-8)
    np.testing.assert_allclose(v2, std_sk**2, rtol=1e-8)


def test_se_kernel_is_papers_form():
    # c(k_i, k_j) = h^2 exp(-((k_i - k_j)/lambda)^2): at tau = lambda it is h^2 / e
    k = SEKernel()
    assert k(np.array([0.0]), np.array([3.0, 7.0]))[0] == pytest.approx(9.0, rel=1e-15)
    assert k(np.array([7.0]), np.array([3.0, 7.0]))[0] == pytest.approx(9.0 / math.e, rel=1e-15)
    X = np.arange(5.0)[:, None]
    sk = (C(9.0) * RBF(7.0 / math.sqrt(2.0)))(X)
    np.testing.assert_allclose(k(X - X.T, np.array([3.0, 7.0])), sk, rtol=1e-14)


def test_constant_mean_gls():
    """'constant': GLS constant mean with its variance (R&W 2.7), against posterior()."""
    y = _signal(3)
    p, sn = np.array([100.0, 6.0]), 0.4
    mu, var = posterior(SEKernel(), p, sn, T_TRAIN, y, T_TEST, mean="constant")
    W, v2 = gp_weights(SEKernel(), p, sn, T_TRAIN, T_TEST, mean="constant")
    np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(y[-1] + W @ (y - y[-1]), mu, rtol=1e-10)
    np.testing.assert_allclose(v2, var, rtol=1e-10)
    # the GLS variance exceeds the known-mean variance
    _, v0 = gp_weights(SEKernel(), p, sn, T_TRAIN, T_TEST, mean="window")
    assert np.all(v2 >= v0)


# --- harmonic kernel ------------------------------------------------------------------
F6, F12 = 6 * 60.0 * 250e-6, 12 * 60.0 * 250e-6  # cycles per sample


def _harmonic_dense_reference(t_a, t_b, p, freqs, envelope):
    """Element-by-element pure-Python evaluation (independent of the vectorised code)."""
    out = np.empty((len(t_a), len(t_b)))
    h, lam = p[0], p[1]
    for i, ti in enumerate(t_a):
        for j, tj in enumerate(t_b):
            tau = float(ti) - float(tj)
            v = h * h * math.exp(-((tau / lam) ** 2))
            per = sum(p[2 + m] ** 2 * math.cos(2 * math.pi * f * tau) for m, f in enumerate(freqs))
            if envelope:
                per *= math.exp(-((tau / p[2 + len(freqs)]) ** 2))
            out[i, j] = v + per
    return out


def _dense_posterior(Kfun, y, sn, noisy):
    """Textbook posterior from explicit matrices, window-mean handling."""
    K = Kfun(T_TRAIN, T_TRAIN) + sn * sn * np.eye(len(T_TRAIN))
    Ks = Kfun(T_TRAIN, T_TEST)
    Kss = Kfun(T_TEST, T_TEST)
    m = y.mean()
    mu = m + Ks.T @ np.linalg.solve(K, y - m)
    var = np.diag(Kss - Ks.T @ np.linalg.solve(K, Ks)) + (sn * sn if noisy else 0.0)
    return mu, var


@pytest.mark.parametrize("envelope", [False, True])
def test_harmonic_kernel_against_dense_reference(envelope):
    kern = make_kernel("harmonic", orders=(6, 12), envelope=envelope)
    assert kern.freqs == pytest.approx((F6, F12))
    p = np.array([20.0, 15.0, 120.0, 40.0] + ([300.0] if envelope else []))
    sn = 0.2
    y = _signal(4)
    ref = _dense_posterior(
        lambda a, b: _harmonic_dense_reference(a, b, p, (F6, F12), envelope), y, sn, True
    )
    mu, var = posterior(kern, p, sn, T_TRAIN, y, T_TEST, mean="window")
    np.testing.assert_allclose(mu, ref[0], rtol=1e-8)
    np.testing.assert_allclose(var, ref[1], rtol=1e-8)
    W, v2 = gp_weights(kern, p, sn, T_TRAIN, T_TEST, mean="window")
    np.testing.assert_allclose(y[-1] + W @ (y - y[-1]), ref[0], rtol=1e-8)
    np.testing.assert_allclose(v2, ref[1], rtol=1e-8)


def test_harmonic_without_envelope_equals_sklearn_composition():
    """cos(w (t_i - t_j)) = cos w t_i cos w t_j + sin w t_i sin w t_j: a DotProduct on
    the features [a cos w t, a sin w t]; the SE acts on an extra feature eps*t through
    an anisotropic RBF whose other length scales are huge (contribution < 1e-20).
    DotProduct also sees eps^2 t_i t_j (< 1e-14 of the kernel with eps = 1e-9)."""
    h, lam, a6, a12, sn = 20.0, 15.0, 120.0, 40.0, 0.2
    eps = 1e-9

    def feats(t):
        t = np.asarray(t, float)
        return np.column_stack(
            [
                eps * t,
                a6 * np.cos(2 * np.pi * F6 * t),
                a6 * np.sin(2 * np.pi * F6 * t),
                a12 * np.cos(2 * np.pi * F12 * t),
                a12 * np.sin(2 * np.pi * F12 * t),
            ]
        )

    big = 1e15
    k_sk = (
        C(h * h, "fixed") * RBF([eps * lam / math.sqrt(2.0), big, big, big, big], "fixed")
        + DotProduct(sigma_0=0.0, sigma_0_bounds="fixed")
        + WhiteKernel(sn * sn, "fixed")
    )
    y = _signal(5)
    gpr = GaussianProcessRegressor(k_sk, alpha=0.0, optimizer=None, normalize_y=False)
    gpr.fit(feats(T_TRAIN), y - y.mean())
    mu_sk, std_sk = gpr.predict(feats(T_TEST), return_std=True)
    kern = make_kernel("harmonic", orders=(6, 12), envelope=False)
    mu, var = posterior(kern, np.array([h, lam, a6, a12]), sn, T_TRAIN, y, T_TEST, mean="window")
    np.testing.assert_allclose(mu, mu_sk + y.mean(), rtol=1e-8)
    np.testing.assert_allclose(var, std_sk**2, rtol=1e-8)


@pytest.mark.parametrize(
    "kern,p",
    [
        (SEKernel(), np.array([3.0, 5.0])),
        (
            HarmonicKernel(freqs=(F6, F12), orders=(6, 12), envelope=False),
            np.array([3.0, 5.0, 2.0, 1.5]),
        ),
        (
            HarmonicKernel(freqs=(F6, F12), orders=(6, 12), envelope=True),
            np.array([3.0, 5.0, 2.0, 1.5, 40.0]),
        ),
    ],
)
def test_kernel_gradients_finite_difference(kern, p):
    tau = np.arange(0.0, 30.0)
    g = kern.grad(tau, p)
    assert len(g) == len(p) == len(kern.param_names)
    for i in range(len(p)):
        e = 1e-6
        up, dn = np.log(p).copy(), np.log(p).copy()
        up[i] += e
        dn[i] -= e
        fd = (kern(tau, np.exp(up)) - kern(tau, np.exp(dn))) / (2 * e)
        np.testing.assert_allclose(g[i], fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kind", ["se", "harmonic"])
def test_nlml_gradient_and_value(kind):
    kern = make_kernel(kind)
    rng = np.random.default_rng(7)
    t = np.array([0, 1, 2, 4, 5, 7, 8, 9, 10, 13, 14, 15, 20, 21, 22, 23])  # with gaps
    Y = rng.standard_normal((len(t), 2)) * 5.0
    theta = np.array([4.0, 3.0, 0.5]) if kind == "se" else np.array([4.0, 3.0, 2.0, 1.0, 60.0, 0.5])
    f, g = nlml_and_grad(np.log(theta), kern, [(t, Y)])
    # value: sum of two independent Gaussian log densities
    Kf = kern(np.abs(t[:, None] - t[None, :]).astype(float), theta[:-1])
    Kf += theta[-1] ** 2 * np.eye(len(t))
    sign, logdet = np.linalg.slogdet(Kf)
    ref = sum(
        0.5 * y @ np.linalg.solve(Kf, y) + 0.5 * logdet + 0.5 * len(t) * math.log(2 * math.pi)
        for y in Y.T
    )
    assert f == pytest.approx(ref, rel=1e-10)
    for i in range(len(theta)):
        e = 1e-6
        up, dn = np.log(theta).copy(), np.log(theta).copy()
        up[i] += e
        dn[i] -= e
        fd = (nlml_and_grad(up, kern, [(t, Y)])[0] - nlml_and_grad(dn, kern, [(t, Y)])[0]) / (2 * e)
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_nlml_equals_sklearn_log_marginal_likelihood():
    y = _signal(8)
    ym = y - y.mean()
    h, lam, sn = 80.0, 4.0, 0.7
    gpr = _sk_se(h, lam, sn, True).fit(T_TRAIN[:, None].astype(float), ym)
    f, _ = nlml_and_grad(np.log([h, lam, sn]), SEKernel(), [(T_TRAIN, ym)])
    assert -f == pytest.approx(gpr.log_marginal_likelihood_value_, rel=1e-10)


def test_robust_cholesky_adds_jitter_and_fails_cleanly():
    a = np.ones((5, 5))  # rank one: needs jitter
    L, jitter = robust_cholesky(a)
    assert jitter > 0.0
    np.testing.assert_allclose(L @ L.T, a + jitter * np.eye(5), rtol=1e-12, atol=1e-12)
    L, jitter = robust_cholesky(np.eye(3) * 2.0)
    assert jitter == 0.0
    from scipy.linalg import LinAlgError

    with pytest.raises(LinAlgError):
        robust_cholesky(-np.eye(3))
    with pytest.raises(LinAlgError):
        robust_cholesky(np.full((2, 2), np.nan))


def test_weights_with_missing_samples_equal_posterior():
    """The slow path (arbitrary integer positions) equals the dense reference."""
    kern = make_kernel("harmonic")
    p = np.array([20.0, 15.0, 120.0, 40.0, 300.0])
    t = np.array([-30, -29, -25, -20, -19, -18, -10, -3, -1, 0])
    y = _signal(9)[: len(t)]
    mu, var = posterior(kern, p, 0.3, t, y, T_TEST, mean="window")
    W, v2 = gp_weights(kern, p, 0.3, t, T_TEST, mean="window")
    np.testing.assert_allclose(y[-1] + W @ (y - y[-1]), mu, rtol=1e-10)
    np.testing.assert_allclose(v2, var, rtol=1e-10)


def test_reml_gradient_and_shift_invariance():
    """REML (restricted=True): gradient = finite differences; invariant to a constant."""
    kern = make_kernel("harmonic")
    rng = np.random.default_rng(12)
    t = np.arange(24)
    Y = rng.standard_normal((24, 3)) * 4.0
    theta = np.log([4.0, 3.0, 2.0, 1.0, 60.0, 0.5])
    f, g = nlml_and_grad(theta, kern, [(t, Y)], restricted=True)
    f2, _ = nlml_and_grad(theta, kern, [(t, Y + 400.0)], restricted=True)
    assert f2 == pytest.approx(f, rel=1e-9)
    for i in range(len(theta)):
        up, dn = theta.copy(), theta.copy()
        up[i] += 1e-6
        dn[i] -= 1e-6
        fd = (
            nlml_and_grad(up, kern, [(t, Y)], restricted=True)[0]
            - nlml_and_grad(dn, kern, [(t, Y)], restricted=True)[0]
        ) / 2e-6
        assert g[i] == pytest.approx(fd, rel=1e-5, abs=1e-6)
    # value: -log of the density of the contrasts B y, B (m-1, m) orthonormal, B 1 = 0
    th = np.exp(theta)
    Kf = kern(np.abs(t[:, None] - t[None, :]).astype(float), th[:-1]) + th[-1] ** 2 * np.eye(24)
    Q, _ = np.linalg.qr(np.column_stack([np.ones(24), rng.standard_normal((24, 23))]))
    B = Q[:, 1:].T
    S = B @ Kf @ B.T
    _, logdet = np.linalg.slogdet(S)
    ref = sum(
        0.5 * (B @ y) @ np.linalg.solve(S, B @ y) + 0.5 * logdet + 0.5 * 23 * math.log(2 * math.pi)
        for y in Y.T
    )
    # the standard REML differs from this contrast density by c/2 log(m) only
    assert f == pytest.approx(ref + 0.5 * Y.shape[1] * math.log(24), rel=1e-9)
