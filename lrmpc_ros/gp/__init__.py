"""Gaussian-process load-current estimator (w_1 = i_o prediction), ROS-free core.

``GPLoadEstimator(GPConfig(...)).make_step(k, i_o)`` returns a :class:`GPPrediction` with
the predictive mean and variance of ``[i_od, i_oq]`` [A] for the offsets 1..H after
sample ``k``, the chi-square confidence radius and the paper's Delta mu: everything
the tube needs for W-hat(k) (eq. (distsethat)). See docs/gp.md.

Concepts and their modules, in the order of one step:

* ``config``              GPConfig: the settings, validated (ValueError naming the key).
* ``samples``             reading one untrusted sample (time index, two currents).
* ``window``              the sliding window: doubled ring buffer, validity masks, gaps,
                          the bad-sample policy, change-point restarts.
* ``prediction_history``  the previous predictions: innovation, Delta mu, revision, resid.
* ``refit``               refit scheduling: when a fit starts, its deterministic adoption
                          at k + refit_latency, warm starts, failed fits.
* ``refit_job``           one refit as a pure function (fit data, fit, tables).
* ``workers``             where a refit runs: inline, a thread or a spawned process.
* ``tables``              precomputed weights, variances, radii and downdates for a
                          stationary kernel on a uniform grid (the ~24 us fast path).
* ``window_posterior``    the posterior of the window: fast path, downdate, exact GP, stale.
* ``prediction``          GPPrediction and GPHyperparameters, what a step returns.
* ``estimator``           GPLoadEstimator, which composes the above.
* ``kernels``, ``fit``    the covariance functions and the GP numerics (posterior,
                          weights, marginal likelihood, hyperparameter fit).
* ``synthetic``           synthetic dq currents of harmonic loads (tests, benchmarks).
"""

from .config import BAD_SAMPLE_POLICIES, KERNELS, REFIT_MODES, GPConfig
from .estimator import GPLoadEstimator
from .fit import (
    MEAN_MODES,
    FitOutcome,
    fit_hyperparameters,
    gp_precision,
    gp_weights,
    nlml_and_grad,
    posterior,
    robust_cholesky,
)
from .kernels import HarmonicKernel, SEKernel, make_kernel
from .prediction import GPHyperparameters, GPPrediction

__all__ = [
    "BAD_SAMPLE_POLICIES",
    "KERNELS",
    "MEAN_MODES",
    "REFIT_MODES",
    "FitOutcome",
    "GPConfig",
    "GPHyperparameters",
    "GPLoadEstimator",
    "GPPrediction",
    "HarmonicKernel",
    "SEKernel",
    "fit_hyperparameters",
    "gp_precision",
    "gp_weights",
    "make_kernel",
    "nlml_and_grad",
    "posterior",
    "robust_cholesky",
]
