"""DG parameters and the LC-filter model in the dq frame (paper eq. (1), (4), (ModelDisc))."""

from lrmpc_ros.model.lc_filter import (
    DiscreteModel,
    continuous_matrices,
    delay_augmented_model,
    discretise_zoh,
    steady_state,
)
from lrmpc_ros.model.params import DGParameters, Uncertainty

__all__ = [
    "DGParameters",
    "DiscreteModel",
    "Uncertainty",
    "continuous_matrices",
    "delay_augmented_model",
    "discretise_zoh",
    "steady_state",
]

from lrmpc_ros.model.lc_filter import plain_model, steady_state_operator  # noqa: E402

__all__ += ["plain_model", "steady_state_operator"]
