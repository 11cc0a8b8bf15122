"""Rebuild the stored robust designs (control/design_table.py) of the shipped configuration.

    python -m lrmpc_ros.apps.design_table [--out FILE] [--check]

Searches, on this machine, the robust K of every DG of every shipped scenario
(config/scenarios) under the shipped params files and under the opt-in overlay
config/lrmpc_ripple_envelope.yaml, and writes the table (default: the packaged
robust_gains.json). ``--check`` searches nothing: it lists the designs the table in use
lacks and exits 1 if there are any.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from lrmpc_ros.apps.orchestrator.settings import dg_settings
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control import design_table, robust_design
from lrmpc_ros.control.tube_controller import TubeControllerConfig, ancillary_gain, model_filter
from plant_sim_node.scenario import load_scenario

#: the params-file sets whose designs are stored (config/ names, in the order given)
PARAMS_SETS = (
    ("lrmpc.yaml", "gp_estimator.yaml"),
    ("lrmpc.yaml", "lrmpc_ripple_envelope.yaml", "gp_estimator.yaml"),
)


def shipped_designs() -> Iterator[tuple[str, DGParameters, TubeControllerConfig]]:
    """(label, the DG as its model sees it, its controller config) of every design the
    shipped scenarios and params sets use (rmpc and lrmpc share one)."""
    for path in sorted((config_dir() / "scenarios").glob("*.yaml")):
        scenario = load_scenario(path.stem)
        for names in PARAMS_SETS:
            files = [config_dir() / n for n in names]
            for dg, spec in scenario.dgs.items():
                cfg = TubeControllerConfig.from_settings(dg_settings(files, dg, "lrmpc")["lrmpc"])
                label = f"{scenario.name} {dg} ({' + '.join(names[:-1])})"
                yield label, model_filter(spec.nominal, cfg), cfg


def missing_designs() -> list[str]:
    """Labels of the shipped designs the table in use does not hold (nothing searched)."""
    missing = []
    robust_design.clear_design_cache()
    with design_table.stored_only():
        for label, params, cfg in shipped_designs():
            try:
                ancillary_gain(params, cfg)
            except design_table.NotStored:
                missing.append(label)
    return missing


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=design_table.DEFAULT_TABLE)
    ap.add_argument("--check", action="store_true", help="list the missing designs only")
    args = ap.parse_args(argv)
    if args.check:
        missing = missing_designs()
        for label in missing:
            print(f"missing: {label}")
        print(f"{len(missing)} shipped designs missing from {design_table.table_path()}")
        return 1 if missing else 0
    os.environ[design_table.TABLE_ENV] = "off"  # search every design here
    design_table.searched.clear()
    robust_design.clear_design_cache()
    t0 = time.perf_counter()
    labels = 0
    for label, params, cfg in shipped_designs():
        n = len(design_table.searched)
        ancillary_gain(params, cfg)
        labels += 1
        new = "searched" if len(design_table.searched) > n else "same as before"
        print(f"{label}: {new} ({time.perf_counter() - t0:.0f} s)", flush=True)
    design_table.write(args.out, design_table.searched)
    print(f"{len(design_table.searched)} designs for {labels} DG settings -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
