"""Droop settings of a DG from params files (config/droop.yaml) and the scenario.

The ``droop`` node of DG ``dgX`` reads config/droop.yaml: ``/**/droop`` holds what every DG
shares, including the one rule for the virtual resistance (``virtual_resistance_pu_per_m``:
R_v = that * m), and ``/dgX/droop`` only the gains m and n of Table I. A scenario may
override any of them per DG (``dgs.dgX.droop: {m: ..., n: ...}``), which is how
four-dg-droop gives its four DGs unequal gains. T_s, S_base, V_base and the transformer
ratio come from the DG's parameters unless set explicitly.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from droop_node.droop import DroopConfig
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.params_file import node_parameters


def default_droop_file() -> Path:
    return config_dir() / "droop.yaml"


def droop_parameters(files: Iterable[str | Path], dg: str) -> dict[str, Any]:
    """Flat parameters of /<dg>/droop from params files (later files win)."""
    out: dict[str, Any] = {}
    for f in files:
        out.update(node_parameters(f, "droop", f"/{dg}"))
    return out


def droop_config(
    dg: str,
    dg_params=None,
    files: Iterable[str | Path] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> DroopConfig:
    """DroopConfig of ``dg``: DG parameters < params files < scenario overrides."""
    values: dict[str, Any] = {}
    if dg_params is not None:
        values.update(
            T_s=dg_params.T_s,
            S_base=dg_params.S_base,
            V_base=dg_params.V_base,
            transformer_ratio=dg_params.transformer_ratio,
            f_n=dg_params.f_0,
        )
    files = [default_droop_file()] if files is None else list(files)
    values.update(droop_parameters(files, dg))
    values.update(dict(overrides or {}))
    try:
        return DroopConfig.from_dict(values)
    except ValueError as exc:
        raise ValueError(f"droop settings of {dg}: {exc}") from None
