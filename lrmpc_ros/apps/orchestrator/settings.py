"""The parameters of every DG's nodes, from params files, and the in-process DG stack.

Both modes read the same params files (config/lrmpc.yaml, config/gp_estimator.yaml or
``--params-file``), so an in-process experiment carries over to the nodes unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from droop_node.config import droop_config
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.params_file import node_parameters
from lrmpc_ros.control.base import Controller
from lrmpc_ros.control.factory import make_controller, make_estimator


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
    files = [config_dir() / "lrmpc.yaml", config_dir() / "gp_estimator.yaml"]
    return {dg: dg_settings(files, dg, controller) for dg in dgs}


@dataclass
class DGStack:
    """One DG's controller side in the in-process run."""

    controller: Controller
    estimator: Any
    reference: Callable[[float], np.ndarray]


def build_dg_stack(
    kind: str, scenario, dg: str, settings: Mapping[str, Mapping[str, Any]]
) -> DGStack:
    """Controller, estimator and (constant) reference of ``dg`` in ``scenario``."""
    spec = scenario.dgs[dg]
    ctrl_settings = dict(settings.get("lrmpc", {}))
    ctrl_settings.pop("controller", None)
    for k in [k for k in ctrl_settings if k.startswith("reference.")]:
        ctrl_settings.pop(k)
    r = np.array([float(spec.v_ref[0]), float(spec.v_ref[1])])
    controller = make_controller(kind, spec.nominal, ctrl_settings)
    # the DG's sampling period is the GP's (GPConfig.T_s), as the ROS planning passes it
    estimator = make_estimator({**settings.get("gp_estimator", {}), "T_s": spec.nominal.T_s})
    return DGStack(controller=controller, estimator=estimator, reference=lambda t, r=r: r)


def droop_configs(scenario, files=None) -> dict[str, Any]:
    """Per DG of a network scenario its DroopConfig (config/droop.yaml < the scenario's
    ``dgs.<dg>.droop``); ValueError naming the scenario file and the DG on a bad setting."""
    if scenario.network is None:
        return {}
    out = {}
    for dg in scenario.dg_names:
        try:
            out[dg] = droop_config(dg, scenario.dgs[dg].nominal, files, scenario.dgs[dg].droop)
        except ValueError as exc:
            raise ValueError(f"{scenario.source}: dgs.{dg}.droop: {exc}") from None
    return out
