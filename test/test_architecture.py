"""The shape of the house (docs/architecture.md), checked where lint-imports cannot.

* No function or method is longer than 100 lines.
* Every module of the plant and droop packages is placed in .importlinter: the core
  contract names every module except the ``node`` adapter, so a new module must be
  classified before it lands (lint-imports itself runs in ``make lint``).
"""

from __future__ import annotations

import ast
import configparser
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("lrmpc_ros", "plant_sim_node", "droop_node")
MAX_FUNCTION_LINES = 100


def _modules(package: str) -> list[str]:
    out = []
    for p in sorted((ROOT / package).rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out


def _long_functions() -> list[str]:
    found = []
    for package in PACKAGES:
        for p in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(p.read_text())
            for node in ast.walk(tree):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > MAX_FUNCTION_LINES:
                        rel = p.relative_to(ROOT)
                        found.append(f"{rel}:{node.lineno} {node.name} ({n} lines)")
    return found


def test_no_function_is_longer_than_100_lines():
    assert not _long_functions(), "\n".join(_long_functions())


def test_every_plant_and_droop_module_is_placed_in_the_import_contracts():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / ".importlinter")
    cores = set(cfg["importlinter:contract:cores-no-ros"]["source_modules"].split())
    missing = [
        m
        for pkg in ("plant_sim_node", "droop_node")
        for m in _modules(pkg)
        if m not in cores and m not in (pkg, f"{pkg}.node")
    ]
    assert not missing, f"classify these modules in .importlinter: {missing}"
