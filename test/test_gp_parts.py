"""The estimator's parts on their own: window, prediction history, refit scheduling."""

from __future__ import annotations

from concurrent.futures import Executor, Future

import numpy as np
import pytest

import lrmpc_ros.gp.estimator as estimator_module
from lrmpc_ros.gp import GPConfig, GPLoadEstimator
from lrmpc_ros.gp.prediction_history import PredictionHistory
from lrmpc_ros.gp.synthetic import switching_scenario
from lrmpc_ros.gp.window import SampleWindow


# --- window -----------------------------------------------------------------------------
def test_window_views_equal_a_plain_list_of_the_samples():
    """Random gaps and bad axes against a list that simply appends every step."""
    rng = np.random.default_rng(3)
    n, capacity = 8, 20
    w = SampleWindow(n, capacity, np.zeros(2), hold_bad_samples=False)
    # before the first sample: empty (invalid) slots
    ref_values, ref_valid, k = [[0.0, 0.0]] * capacity, [[False, False]] * capacity, 0
    for _ in range(300):
        k += 1 + (int(rng.integers(1, 4)) if rng.random() < 0.1 else 0)
        gap = k - 1 - (w.k_last if w.k_last is not None else k - 1)
        ref_values += [[np.nan, np.nan]] * gap
        ref_valid += [[False, False]] * gap
        w.advance_to(k)
        x = rng.normal(size=2)
        bad = rng.random(2) < 0.1
        x, valid = w.apply_bad_sample_policy(k, x, bad)
        w.push(k, x, valid, valid & ~bad)
        ref_values.append(list(x))
        ref_valid.append(list(valid))
        for m in (1, n, capacity):
            values, mask = w.latest(m)
            np.testing.assert_array_equal(values, np.array(ref_values[-m:]))
            np.testing.assert_array_equal(mask, np.array(ref_valid[-m:]))
        for a in range(2):
            assert w.is_full(a, k) == bool(np.all(np.array(ref_valid[-n:])[:, a]))


def test_window_hold_policy_and_change_point_restart():
    w = SampleWindow(4, 4, np.array([1.0, 2.0]), hold_bad_samples=True)
    w.advance_to(0)
    x, valid = w.apply_bad_sample_policy(0, np.array([np.nan, 5.0]), np.array([True, False]))
    # nothing valid seen on d yet: missing, not held at the prior mean
    assert np.isnan(x[0]) and x[1] == 5.0 and valid.tolist() == [False, True]
    w.push(0, x, valid, valid & np.array([False, True]))
    for k in range(1, 6):
        w.advance_to(k)
        x, valid = w.apply_bad_sample_policy(k, np.array([10.0 + k, 20.0]), np.zeros(2, bool))
        w.push(k, x, valid, valid)
    x, valid = w.apply_bad_sample_policy(6, np.array([np.inf, 3.0]), np.array([True, False]))
    assert x.tolist() == [15.0, 3.0] and valid.all()  # held at the last valid d value
    w.restart(1, 5)  # change point on q at k = 5: samples before 5 no longer count
    assert w.is_full(0, 5) and not w.is_full(1, 5)
    assert w.prediction_mask(5)[:, 1].tolist() == [False, False, False, True]
    assert w.prediction_mask(5)[:, 0].all()
    with pytest.raises(ValueError, match="window"):
        SampleWindow(5, 4, np.zeros(2), False)


# --- prediction history -----------------------------------------------------------------
def test_history_running_maxima_equal_a_direct_computation():
    """dmu and dmu_revision: maxima over the last ``steps`` steps that had a previous
    prediction (the first step has none: zeros)."""
    rng = np.random.default_rng(5)
    steps, H = 7, 3
    h = PredictionHistory(steps)
    means = [rng.normal(size=(H, 2)) * 10 for _ in range(40)]
    zeros = np.zeros(2)
    for t, m in enumerate(means):
        dmu, revision, _ = h.record(m, np.ones((H, 2)))
        rows = range(max(1, t - steps + 1), t + 1)
        dmu_ref = np.max([zeros] + [np.abs(means[s][0] - means[s - 1][0]) for s in rows], axis=0)
        revision_ref = np.max(
            [zeros] + [np.abs(means[s][:-1] - means[s - 1][1:]).max(axis=0) for s in rows],
            axis=0,
        )
        np.testing.assert_array_equal(dmu, dmu_ref)
        np.testing.assert_array_equal(revision, revision_ref)


def test_history_innovation_is_the_error_in_predicted_sigmas():
    h = PredictionHistory(4)
    assert h.score(np.array([1.0, 1.0]), np.ones(2, bool)).tolist() == [0.0, 0.0]  # none yet
    h.record(np.array([[10.0, 20.0], [0.0, 0.0]]), np.array([[4.0, 0.25], [1.0, 1.0]]))
    inn = h.score(np.array([16.0, 19.0]), np.array([True, False]))
    assert inn.tolist() == [3.0, 0.0]  # |16 - 10| / 2; q unusable
    _, _, resid = h.record(np.zeros((2, 2)), np.ones((2, 2)))
    assert resid.tolist() == [6.0, 0.0]
    h.forget()
    assert h.score(np.array([5.0, 5.0]), np.ones(2, bool)).tolist() == [0.0, 0.0]


# --- refit scheduling -------------------------------------------------------------------
class _RunOnJoin(Executor):
    """A worker that is always late: the job runs only when the scheduler joins it."""

    def __init__(self):
        self.jobs = 0

    def submit(self, fn, /, *args, **kwargs):
        executor = self

        class _Late(Future):
            def result(self, timeout=None):
                if not super().done():
                    executor.jobs += 1
                    self.set_result(fn(*args, **kwargs))
                return super().result()

        return _Late()


def test_predictions_do_not_depend_on_the_executor(monkeypatch):
    """Sync (inline) against an executor whose every fit is late: same bits, and the
    late fits are counted as joins at their adoption steps."""
    y, _ = switching_scenario(n_steps=700)
    cfg = dict(refit_interval=150, refit_latency=100, kernel="harmonic", fit_window=96)

    def run(**extra):
        with GPLoadEstimator(GPConfig(**cfg, **extra)) as est:
            preds = [est.make_step(k, y[k]) for k in range(len(y))]
            return preds, dict(est.join_stats)

    inline, inline_joins = run(refit_mode="sync")
    late_executor = _RunOnJoin()
    monkeypatch.setattr(estimator_module, "make_executor", lambda mode: late_executor)
    late, late_joins = run(refit_mode="thread")
    assert late_executor.jobs == 4 and late_joins["blocked"] == 4 and inline_joins["blocked"] == 0
    assert [p.fit_count for p in late] == [p.fit_count for p in inline]
    assert late[-1].fit_count == 4
    for a, b in zip(inline, late, strict=True):
        for name in ("mean", "var", "radius", "dmu", "dmu_revision", "resid", "innovation"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.hyperparameters == b.hyperparameters


def test_adoption_steps_are_start_plus_latency():
    """First fit once min_fit_samples (48) are in: started at k = 47, adopted at 47 + 30;
    then every 100 steps."""
    y, _ = switching_scenario(n_steps=400)
    with GPLoadEstimator(GPConfig(refit_mode="sync", refit_interval=100, refit_latency=30)) as est:
        counts = [est.make_step(k, y[k]).fit_count for k in range(len(y))]
    adopted = [k for k in range(1, len(y)) if counts[k] != counts[k - 1]]
    assert adopted == [77, 177, 277, 377]


@pytest.mark.parametrize("kernel", ["se", "harmonic"])
def test_start_up_window_uses_the_precomputed_recent_weights_exactly(kernel):
    """A window holding only its newest m samples (start-up, a change-point restart) is
    predicted from the tables' ``recent`` weights: equal to the dense reference posterior
    of those m samples (an LU solve, independent of gp_weights) at every m, and to the
    per-step Cholesky it replaces bit for bit."""
    from lrmpc_ros.gp import make_kernel, posterior
    from lrmpc_ros.gp.fit import gp_weights
    from lrmpc_ros.gp.tables import build_tables

    cfg = GPConfig(window=24, horizon=5, kernel=kernel, refit_interval=0, mean="constant")
    kern = make_kernel(kernel)
    th = cfg.theta0()
    rng = np.random.default_rng(11)
    est = GPLoadEstimator(cfg)
    t_test = np.arange(1, cfg.horizon + 1)
    tables = build_tables(cfg, cfg.build_kernel(), (th, th), 5.99)
    for m in range(1, cfg.window):
        W_m, var_m = tables.recent[0][m - 1]
        W_ref, var_ref = gp_weights(
            kern, th[:-1], float(th[-1]), np.arange(-m + 1, 1), t_test, "constant"
        )
        assert W_m.tobytes() == W_ref.tobytes() and var_m.tobytes() == var_ref.tobytes()
    Y = 40.0 + rng.normal(0.0, 2.0, size=(cfg.window - 1, 2))
    for k in range(cfg.window - 1):
        p = est.make_step(k, Y[k])
        m = k + 1
        mu, var = posterior(kern, th[:-1], th[-1], np.arange(m), Y[:m, 0], k + t_test)
        scale = np.max(np.abs(Y[:m, 0]))  # Cholesky here, LU in the reference
        np.testing.assert_allclose(p.mean[:, 0], mu, rtol=1e-9, atol=1e-9 * scale)
        np.testing.assert_allclose(p.var[:, 0], var, rtol=1e-9)
        assert p.n_samples == (m, m) and not p.fast_path
    est.close()
