"""The parameters of every DG's nodes, from params files, and the in-process DG stack.

Both modes read the same params files (config/lrmpc.yaml, config/gp_estimator.yaml or
``--params-file``), so an in-process experiment carries over to the nodes unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from droop_node.config import droop_config
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.params_file import node_parameters
from lrmpc_ros.control import design_table
from lrmpc_ros.control.base import Controller
from lrmpc_ros.control.factory import make_controller, make_estimator
from lrmpc_ros.control.pi import PIConfig
from lrmpc_ros.control.robustness import design_box_warning, tube_room_warning
from lrmpc_ros.control.tube_controller import (
    MODEL_FILTER_FIELDS,
    TubeControllerConfig,
    ancillary_design_key,
    ancillary_gain,
    model_filter,
)
from lrmpc_ros.gp import GPConfig


def dg_settings(files: Iterable[str | Path], dg: str, controller: str) -> dict[str, dict[str, Any]]:
    """Parameters of /<dg>/lrmpc and /<dg>/gp_estimator from params files (later files win)."""
    out: dict[str, dict[str, Any]] = {"lrmpc": {}, "gp_estimator": {}}
    for f in files:
        for node in out:
            out[node].update(node_parameters(f, node, f"/{dg}"))
    out["lrmpc"]["controller"] = controller
    return out


def _type_error(default: Any, value: Any) -> str | None:
    """Why ``value`` cannot stand for a setting whose default is ``default`` (None: it can)."""
    if isinstance(default, bool):
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(default, int):
        return None if number and value == int(value) else f"must be an integer, got {value!r}"
    if isinstance(default, float):
        return None if number else f"must be a number, got {value!r}"
    if isinstance(default, str):
        return None if isinstance(value, str) else f"must be a string, got {value!r}"
    return None


def _check_types(settings: Mapping[str, Any], prefix: str, config) -> None:
    """Every ``<prefix>.<field>`` of ``settings`` of the type of the field's default."""
    defaults = {f.name: f.default for f in fields(config)}
    for key, value in settings.items():
        name = key[len(prefix) + 1 :]
        if key.startswith(prefix + ".") and name in defaults:
            reason = _type_error(defaults[name], value)
            if reason:
                raise ValueError(f"parameter '{key}' {reason}")


def check_settings(settings: Mapping[str, Mapping[str, Any]], controller: str) -> None:
    """The settings a run uses, checked before anything starts (both modes): the types of
    the controller's (``mpc.*`` or ``pi.*``) and every GP setting, then the cores' own
    checks of the values. ValueError naming the node and the key."""
    for dg, nodes in settings.items():
        ctrl = nodes.get("lrmpc", {})
        try:
            if controller == "pi":
                _check_types(ctrl, "pi", PIConfig)
                PIConfig.from_dict({k[3:]: v for k, v in ctrl.items() if k.startswith("pi.")})
            else:
                _check_types(ctrl, "mpc", TubeControllerConfig)
                TubeControllerConfig.from_settings(ctrl)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"/{dg}/lrmpc: {exc}") from None
        try:
            GPConfig.from_dict(nodes.get("gp_estimator", {}))
        except (ValueError, TypeError) as exc:
            raise ValueError(f"/{dg}/gp_estimator: {exc}") from None


def design_box_warnings(scenario, settings) -> list[str]:
    """One line per DG whose true plant lies outside its controller's design box
    (control.robustness.design_box_warning), and per DG whose model is moved
    (mpc.model_d*_rel) with a tube that leaves little room in X
    (control.robustness.tube_room_warning: it searches K, seconds, cached for the run in
    this process): the run goes on, without the guarantee."""
    out = []
    for dg, spec in scenario.dgs.items():
        ctrl_settings = settings.get(dg, {}).get("lrmpc", {})
        cfg = TubeControllerConfig.from_settings(ctrl_settings)
        warnings = [design_box_warning(spec.uncertainty, cfg)]
        moved = any(getattr(cfg, name) for name in MODEL_FILTER_FIELDS)
        if moved and ctrl_settings.get("controller", "lrmpc") in ("rmpc", "lrmpc"):
            p = model_filter(spec.nominal, cfg)
            warnings.append(tube_room_warning(ancillary_gain(p, cfg), p, cfg))
        out.extend(f"{dg}: {w}" for w in warnings if w is not None)
    return out


def run_design_table(scenario, controller: str, settings, directory: Path) -> Path | None:
    """For a run whose nodes are separate processes: the robust designs of its tube
    controllers that the table in use (control/design_table.py) lacks are found here, once
    (a search: seconds each), and written with that table's entries to
    ``directory``/robust_gains.json, for the nodes' ``LRMPC_DESIGN_TABLE``. A DG or setting
    outside the shipped table then costs one search per run instead of one per node
    process. None: nothing to add (every design stored, no tube controller, or the table
    off)."""
    if controller not in ("rmpc", "lrmpc") or design_table.table_path() is None:
        return None
    added = {}
    for dg, spec in scenario.dgs.items():
        cfg = TubeControllerConfig.from_settings(settings.get(dg, {}).get("lrmpc", {}))
        p = model_filter(spec.nominal, cfg)
        key = ancillary_design_key(p, cfg)
        if design_table.lookup(key) is None:
            ancillary_gain(p, cfg)  # searched here (or earlier in this process: cached)
            added[key] = design_table.searched[key]
    if not added:
        return None
    path = Path(directory) / "robust_gains.json"
    design_table.write(path, {**design_table.entries(), **added})
    return path


def load_warnings(scenario) -> list[str]:
    """One line per load whose apparent power exceeds the rating that supplies it: its
    DG's S_base (a load on a DG's bus), or all DGs' together (a network bus)."""
    ratings = {dg: spec.nominal.S_base for dg, spec in scenario.dgs.items()}
    total = sum(ratings.values())
    out = []
    for load in scenario.loads:
        s = _apparent_power(load)
        rating = ratings.get(load.bus, total)
        if s > rating:
            supply = load.bus if load.bus in ratings else f"the {len(ratings)} DGs together"
            out.append(
                f"load '{load.name}' ({s / 1e6:.3g} MVA) exceeds the rating of {supply} "
                f"({rating / 1e6:.3g} MVA)"
            )
    return out


def _apparent_power(load) -> float:
    """[VA] of a load at rated voltage (a harmonic load: fundamental and harmonics)."""
    if load.type == "constant_impedance":
        return float(load.S)
    if load.type == "harmonic":
        return float(load.S1) * math.sqrt(1.0 + (float(load.thd) / 100.0) ** 2)
    return math.hypot(float(load.P), float(load.Q))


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
    kind: str,
    scenario,
    dg: str,
    settings: Mapping[str, Mapping[str, Any]],
    with_estimator: bool = True,
) -> DGStack:
    """Controller, estimator (None without ``with_estimator``: a GP in process mode
    spawns a worker process; close it with ``estimator.close()``) and (constant)
    reference of ``dg`` in ``scenario``."""
    spec = scenario.dgs[dg]
    ctrl_settings = dict(settings.get("lrmpc", {}))
    ctrl_settings.pop("controller", None)
    for k in [k for k in ctrl_settings if k.startswith("reference.")]:
        ctrl_settings.pop(k)
    r = np.array([float(spec.v_ref[0]), float(spec.v_ref[1])])
    controller = make_controller(kind, spec.nominal, ctrl_settings)
    # the DG's sampling period is the GP's (GPConfig.T_s), as the ROS planning passes it
    estimator = (
        make_estimator({**settings.get("gp_estimator", {}), "T_s": spec.nominal.T_s})
        if with_estimator
        else None
    )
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
