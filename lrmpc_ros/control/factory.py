"""Build a DG's controller side (controller + GP estimator + reference) from parameters.

Used identically by the in-process runner and by the ROS nodes, so both run the same
objects with the same settings. Settings are the flat ROS parameters of the DG's
``lrmpc`` and ``gp_estimator`` nodes (config/lrmpc.yaml, config/gp_estimator.yaml).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lrmpc_ros.control.base import Controller
from lrmpc_ros.params_file import node_parameters

CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")


def _sub(settings: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    p = prefix + "."
    return {k[len(p) :]: v for k, v in settings.items() if k.startswith(p)}


def dg_settings(files: Iterable[str | Path], dg: str, controller: str) -> dict[str, dict[str, Any]]:
    """Parameters of /<dg>/lrmpc and /<dg>/gp_estimator from params files (later files win)."""
    out: dict[str, dict[str, Any]] = {"lrmpc": {}, "gp_estimator": {}}
    for f in files:
        for node in out:
            out[node].update(node_parameters(f, node, f"/{dg}"))
    out["lrmpc"]["controller"] = controller
    return out


def default_settings(dgs: Iterable[str], controller: str) -> dict[str, dict[str, dict[str, Any]]]:
    """Per-DG settings from the shipped params files config/lrmpc.yaml, gp_estimator.yaml."""
    from lrmpc_ros.config_paths import config_dir

    files = [config_dir() / "lrmpc.yaml", config_dir() / "gp_estimator.yaml"]
    return {dg: dg_settings(files, dg, controller) for dg in dgs}


@dataclass
class DGStack:
    controller: Controller
    estimator: Any
    reference: Callable[[float], np.ndarray]


def make_controller(kind: str, params, settings: Mapping[str, Any]) -> Controller:
    """A controller of ``kind`` for nominal DG ``params`` with the lrmpc node's settings."""
    if kind not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {kind!r}")
    if kind == "pi":
        from lrmpc_ros.control.pi import PIConfig, PIController

        return PIController(params, PIConfig.from_dict(_sub(settings, "pi")))
    from lrmpc_ros.control.tube_controller import MicrogridTubeController, TubeControllerConfig

    cfg = TubeControllerConfig.from_settings(kind, settings)
    return MicrogridTubeController(kind, params, cfg)


def make_estimator(settings: Mapping[str, Any]):
    from lrmpc_ros.gp import GPConfig, GPLoadEstimator

    return GPLoadEstimator(GPConfig.from_dict(dict(settings)))


def build_dg_stack(
    kind: str, scenario, dg: str, settings: Mapping[str, Mapping[str, Any]]
) -> DGStack:
    spec = scenario.dgs[dg]
    ctrl_settings = dict(settings.get("lrmpc", {}))
    ctrl_settings.pop("controller", None)
    for k in [k for k in ctrl_settings if k.startswith("reference.")]:
        ctrl_settings.pop(k)
    r = np.array([float(spec.reference[0]), float(spec.reference[1])])
    controller = make_controller(kind, spec.parameters, ctrl_settings)
    estimator = make_estimator(settings.get("gp_estimator", {}))
    return DGStack(controller=controller, estimator=estimator, reference=lambda t, r=r: r)
