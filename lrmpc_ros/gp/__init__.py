"""Gaussian-process load-current estimator (w_1 = i_o prediction), ROS-free core.

``GPLoadEstimator(GPConfig(...)).step(k, i_o)`` returns a :class:`GPPrediction` with
the predictive mean and variance of ``[i_od, i_oq]`` [A] for the offsets 1..H after
sample ``k``, the chi-square confidence radius and the paper's Delta mu: everything
the tube needs for W-hat(k) (eq. (distsethat)). See docs/gp.md.
"""

from .config import BAD_SAMPLE_POLICIES, KERNELS, REFIT_MODES, GPConfig
from .estimator import GPHyperparameters, GPLoadEstimator, GPPrediction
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
