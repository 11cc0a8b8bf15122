"""The LC-filter model of one DG in the dq frame (paper eq. (4), (ModelDisc)), discretised.

The DG's parameters (Table I) are :mod:`lrmpc_ros.common.dg`: the plant uses them too.
:mod:`.loaded_filter` adds a series R-L load as two states (robustness checks only).
"""

from lrmpc_ros.model.lc_filter import (
    DiscreteModel,
    continuous_matrices,
    delay_augmented_model,
    discretise_zoh,
    plain_model,
    steady_state,
    steady_state_operator,
)

__all__ = [
    "DiscreteModel",
    "continuous_matrices",
    "delay_augmented_model",
    "discretise_zoh",
    "plain_model",
    "steady_state",
    "steady_state_operator",
]
