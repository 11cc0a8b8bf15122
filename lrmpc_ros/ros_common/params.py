"""Parameter declaration and validation of the ROS nodes.

Every node parameter is a :class:`ParamSpec`: its default, a description with the unit,
an optional numeric range or choice list, and whether it is read-only (a change at run
time makes no sense, e.g. the scenario). :func:`declare` declares them with a full
ParameterDescriptor, validates the values once at start-up (a bad value raises
:class:`ParameterError` naming the parameter; the node's ``main`` turns it into a log line
and a non-zero exit) and :func:`on_set_callback` applies the same checks to changes at
run time, rejecting them with the reason. A change at run time may come from anyone on
the domain, so it can be held to a tighter lower bound (``runtime_lo``: a timeout that
keeps the loop safe) than the start-up value the run was configured with; ``use_sim_time``
never changes mid-run.

Shared by several nodes: :func:`model_specs` (``model.*``, the DG's nominal parameters,
from which its signal bounds follow) and :func:`run_id_spec` (the run the node belongs to).

The cores' own settings (config/lrmpc.yaml, config/gp_estimator.yaml: keys of
TubeControllerConfig, PIConfig, GPConfig) are not redeclared here with their own
descriptors: :func:`declare_core_overrides` declares exactly the keys given in the params
file (read-only), so the core receives the very same flat dict as in ``--mode
inprocess`` and validates it itself (its ValueError names the key).
"""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.inbound import check_run_id


class ParameterError(ValueError):
    """A node parameter has a bad value; the message names the parameter."""


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    unit: str = ""
    read_only: bool = False
    lo: float | None = None  # inclusive, also declared as the descriptor's range
    hi: float | None = None
    positive: bool = False  # strictly > 0 (not expressible in a ROS range)
    choices: tuple[str, ...] = ()
    runtime_lo: float | None = None  # a change at run time must be >= this

    def __post_init__(self) -> None:
        if self.runtime_lo is not None and self.read_only:
            raise ValueError(f"{self.name}: a read-only parameter has no run-time bound")

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += f"; one of {', '.join(self.choices)}"
        if self.runtime_lo is not None:
            text += f"; a change at run time >= {self.runtime_lo:g}"
        d = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.lo is not None and self.hi is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [
                    IntegerRange(from_value=int(self.lo), to_value=int(self.hi), step=1)
                ]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.lo), to_value=float(self.hi), step=0.0)
                ]
        elif self.positive:
            d.additional_constraints = "> 0"
        return d

    def check(self, value: Any) -> str | None:
        """None if ``value`` is acceptable, else the reason."""
        d = self.default
        if isinstance(d, bool):
            if not isinstance(value, bool):
                return f"must be a bool, got {value!r}"
            return None
        if isinstance(d, (int, float)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"must be a number, got {value!r}"
            if isinstance(d, int) and not isinstance(value, int):
                return f"must be an integer, got {value!r}"
            v = float(value)
            if not math.isfinite(v):
                return f"must be finite, got {value!r}"
            if self.positive and v <= 0:
                return f"must be > 0, got {value!r}"
            if self.lo is not None and v < self.lo:
                return f"must be >= {self.lo}, got {value!r}"
            if self.hi is not None and v > self.hi:
                return f"must be <= {self.hi}, got {value!r}"
            return None
        if isinstance(d, str):
            if not isinstance(value, str):
                return f"must be a string, got {value!r}"
            if self.choices and value not in self.choices:
                return f"must be one of {list(self.choices)}, got {value!r}"
        return None

    def check_change(self, value: Any) -> str | None:
        """:meth:`check` for a change at run time (read-only aside): also ``runtime_lo``."""
        reason = self.check(value)
        if reason is None and self.runtime_lo is not None and float(value) < self.runtime_lo:
            reason = f"must be >= {self.runtime_lo:g} when changed at run time, got {value!r}"
        return reason


_MODEL_UNITS = {
    "R_f": "ohm",
    "L_f": "H",
    "C_f": "F",
    "f_0": "Hz",
    "S_base": "VA",
    "V_base": "V",
    "V_dc": "V",
    "T_s": "s",
    "delay": "s",
    "transformer_ratio": "-",
}
MODEL_PREFIX = "model."


def model_specs() -> list[ParamSpec]:
    """``model.*``: the DG's nominal parameters (what its nodes know), read-only."""
    d = DGParameters()
    return [
        ParamSpec(
            f"{MODEL_PREFIX}{name}",
            float(getattr(d, name)),
            f"nominal DG parameter {name} (default: Table I, corrected)",
            unit,
            read_only=True,
            positive=True,
        )
        for name, unit in _MODEL_UNITS.items()
    ]


def model_of(values: Mapping[str, Any]) -> DGParameters:
    """The DGParameters of the ``model.*`` values among ``values`` (ParameterError if bad)."""
    try:
        return DGParameters.from_dict(
            {k[len(MODEL_PREFIX) :]: v for k, v in values.items() if k.startswith(MODEL_PREFIX)}
        )
    except ValueError as exc:
        raise ParameterError(f"parameters model.*: {exc}") from None


def run_id_spec() -> ParamSpec:
    """``run_id``: the run this node belongs to (given by lrmpc-launch; '' when standalone).
    Its messages carry it as their frame's prefix and it takes only messages that do."""
    return ParamSpec(
        "run_id",
        "",
        "identity of the run (lrmpc-launch gives every node of a run the same random id; "
        "'' standalone: messages of any run are taken)",
        read_only=True,
    )


def declared_run_id(values: Mapping[str, Any]) -> str:
    """The checked ``run_id`` of declared ``values`` (ParameterError if malformed)."""
    try:
        return check_run_id(values["run_id"])
    except ValueError as exc:
        raise ParameterError(f"parameter 'run_id' {exc}") from None


def python_value(value: Any) -> Any:
    """A parameter value as plain Python (array.array -> list), as yaml.safe_load gives it."""
    if isinstance(value, array.array):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def declare(node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return their values; ParameterError on a bad one."""
    values: dict[str, Any] = {}
    for s in specs:
        try:
            p = node.declare_parameter(s.name, s.default, s.descriptor())
        except ParameterException as exc:  # wrong type or out of the descriptor's range
            raise ParameterError(f"parameter '{s.name}': {exc}") from None
        v = python_value(p.value)
        reason = s.check(v)
        if reason:
            raise ParameterError(f"parameter '{s.name}' {reason}")
        values[s.name] = v
    return values


def declare_core_overrides(
    node, exclude: Iterable[str], exclude_prefixes: Iterable[str] = (), what: str = "core"
) -> dict[str, Any]:
    """Declare (read-only) every parameter override of ``node`` not in ``exclude``.

    Returns them as a flat dict of plain Python values: exactly what the params file gave,
    as :func:`lrmpc_ros.common.params_file.node_parameters` reads it for the in-process mode.
    """
    exclude = set(exclude)
    prefixes = tuple(exclude_prefixes)
    overrides: Mapping[str, Any] = getattr(node, "_parameter_overrides", {})
    out: dict[str, Any] = {}
    for name in sorted(overrides):
        if name in exclude or name.startswith(prefixes) or name == "use_sim_time":
            continue
        if node.has_parameter(name):
            value = node.get_parameter(name).value
        else:
            desc = ParameterDescriptor(
                description=f"{what} setting, passed unchanged to the core (fixed at start-up)",
                read_only=True,
                dynamic_typing=True,
            )
            value = node.declare_parameter(name, overrides[name].value, desc).value
        out[name] = python_value(value)
    return out


def on_set_callback(
    specs: Iterable[ParamSpec],
    apply: Callable[[str, Any], None] | None = None,
    fixed: Iterable[str] = (),
) -> Callable:
    """An ``add_on_set_parameters_callback`` callback: checks with the specs, then ``apply``.

    Read-only specs and the names in ``fixed`` (the core settings) are rejected with a
    reason; accepted values are passed to ``apply(name, value)``.
    """
    by_name = {s.name: s for s in specs}
    fixed = set(fixed)

    def callback(params) -> SetParametersResult:
        accepted = []
        for p in params:
            name, value = p.name, python_value(p.value)
            s = by_name.get(name)
            if s is None:
                if name == "use_sim_time":
                    return SetParametersResult(
                        successful=False, reason="'use_sim_time' is fixed at start-up"
                    )
                if name in fixed:
                    return SetParametersResult(
                        successful=False,
                        reason=f"'{name}' is a core setting fixed at start-up; restart the node",
                    )
                continue
            if s.read_only:
                return SetParametersResult(successful=False, reason=f"'{name}' is read-only")
            reason = s.check_change(value)
            if reason:
                return SetParametersResult(successful=False, reason=f"'{name}' {reason}")
            accepted.append((name, value))
        if apply is not None:
            for name, value in accepted:
                apply(name, value)
        return SetParametersResult(successful=True)

    return callback
