"""Where the package's config/ directory is: source tree, installed share/, or ament index.

Order: $LRMPC_CONFIG_DIR, the source checkout (editable install), <prefix>/share/lrmpc_ros/config,
then ament_index_python (a colcon install on a system ROS 2).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def config_dir() -> Path:
    candidates = []
    env = os.environ.get("LRMPC_CONFIG_DIR")
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    candidates.append(Path(sys.prefix) / "share" / "lrmpc_ros" / "config")
    for c in candidates:
        if (c / "scenarios").is_dir():
            return c
    try:  # a colcon/ament install
        from ament_index_python.packages import get_package_share_directory

        c = Path(get_package_share_directory("lrmpc_ros")) / "config"
        if c.is_dir():
            return c
    except Exception:  # noqa: BLE001 - ament index absent or package not registered
        pass
    raise FileNotFoundError(
        "cannot find lrmpc_ros config/ directory; looked in "
        + ", ".join(str(c) for c in candidates)
        + " and the ament index; set LRMPC_CONFIG_DIR"
    )


def scenario_path(name_or_path: str | os.PathLike) -> Path:
    """A scenario file: an existing path, or a name in config/scenarios/ (with or without .yaml)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return p
    d = config_dir() / "scenarios"
    for cand in (d / f"{p.name}.yaml", d / p.name):
        if cand.is_file():
            return cand
    known = sorted(f.stem for f in d.glob("*.yaml"))
    raise FileNotFoundError(f"scenario {str(name_or_path)!r} not found; known scenarios: {known}")
