"""Build a DG's controller and GP estimator from the flat parameters of its nodes.

Used identically by the in-process runner and by the ROS nodes, so both run the same
objects with the same settings. Settings are the flat ROS parameters of the DG's
``lrmpc`` and ``gp_estimator`` nodes (config/lrmpc.yaml, config/gp_estimator.yaml).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from lrmpc_ros.control.base import Controller
from lrmpc_ros.control.pi import PIConfig, PIController
from lrmpc_ros.control.tube_controller import MicrogridTubeController, TubeControllerConfig
from lrmpc_ros.gp import GPConfig, GPLoadEstimator

CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")


def _sub(settings: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    p = prefix + "."
    return {k[len(p) :]: v for k, v in settings.items() if k.startswith(p)}


def make_controller(kind: str, params, settings: Mapping[str, Any]) -> Controller:
    """A controller of ``kind`` for nominal DG ``params`` with the lrmpc node's settings."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {kind!r}")
    if kind == "pi":
        return PIController(params, PIConfig.from_dict(_sub(settings, "pi")))
    cfg = TubeControllerConfig.from_settings(settings)
    return MicrogridTubeController(kind, params, cfg)


def make_estimator(settings: Mapping[str, Any]) -> GPLoadEstimator:
    """The GP load-current estimator with the gp_estimator node's settings."""
    return GPLoadEstimator(GPConfig.from_dict(dict(settings)))
