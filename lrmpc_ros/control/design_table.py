"""Stored robust designs: the K search's results for the shipped DGs and settings.

The search of the robust ancillary gain (control/robust_design.py, Nelder-Mead in
tube/robust_gain.py) costs 3 to 32 s per DG at start-up, and it is not portable: on CPUs
with and without AVX-512 the last bits of its objective differ, its path forks, and it
ends at a slightly different K (rmpc's v_d tube 373.11 / 373.33 / 374.39 V seen, the
droop networks' lrmpc THD up to 15 % apart). The table holds the theta each shipped
design ended at, so a controller starts in a fraction of a second with the same K on
every CPU; any other design is searched as before.

An entry is found by :func:`problem_key`: a SHA-256 of everything the search depends on,
its numbers quantised to 1e-9 of each array's largest entry (a platform's rounding, about
1e-15, does not move them), with the source of the search's functions and the versions
of numpy and scipy (a changed objective, algorithm or Nelder-Mead leaves every entry
unused, and test_design_table names the designs then missing). A stored theta is used
only if it still passes the search's own acceptance (worst-vertex rho <= rho_max + 1e-3,
control/robust_design.py).

``LRMPC_DESIGN_TABLE``: the table file to read (default: robust_gains.json beside this
module), or ``off`` to search every design. Rebuild the shipped entries (searches on
this machine, about 10 s) with ``python -m lrmpc_ros.apps.design_table``.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import inspect
import json
import os
import platform
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import scipy

#: the packaged table (rebuilt by lrmpc_ros.apps.design_table)
DEFAULT_TABLE = Path(__file__).with_name("robust_gains.json")
TABLE_ENV = "LRMPC_DESIGN_TABLE"
FORMAT = 1
_QUANTUM = 1e-9

#: the searches this process ran: key -> entry (what a rebuild writes)
searched: dict[str, dict[str, Any]] = {}
_stored_only = False


class NotStored(LookupError):
    """A design that is not in the table, asked for under :func:`stored_only`."""


@contextlib.contextmanager
def stored_only():
    """Within: a design missing from the table raises :class:`NotStored` instead of
    being searched (the table's completeness check; clear the design cache first)."""
    global _stored_only
    _stored_only, before = True, _stored_only
    try:
        yield
    finally:
        _stored_only = before


def check_search_allowed(key: str) -> None:
    """Raise :class:`NotStored` under :func:`stored_only`."""
    if _stored_only:
        raise NotStored(key)


def _quantised(a) -> list:
    """``a`` as integers in units of 1e-9 of its largest |entry| (and that scale to 9
    significant digits): the same on every platform unless an entry sits on a rounding
    boundary, which costs one search, never a wrong K."""
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError("problem_key: the design problem has non-finite numbers")
    scale = float(np.max(np.abs(a))) if a.size else 0.0
    if scale == 0.0:
        return [list(a.shape), "0"]
    q = np.rint(a / (scale * _QUANTUM)).astype(np.int64)
    return [list(a.shape), f"{scale:.9e}", q.ravel().tolist()]


def problem_key(arrays: Iterable, scalars: Iterable, functions: Iterable[Callable]) -> str:
    """The key of a design problem: its arrays (quantised), its scalars (None or floats,
    quantised likewise) and the source of the functions that search and score it."""
    parts: list[Any] = [FORMAT, np.__version__, scipy.__version__]
    parts += [_quantised(a) for a in arrays]
    parts += [None if s is None else _quantised(float(s)) for s in scalars]
    parts += [inspect.getsource(f) for f in functions]
    blob = json.dumps(parts, separators=(",", ":"), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def table_path() -> Path | None:
    """The table file in use (None: ``LRMPC_DESIGN_TABLE=off``)."""
    env = os.environ.get(TABLE_ENV, "").strip()
    if env.lower() == "off":
        return None
    return Path(env) if env else DEFAULT_TABLE


@functools.lru_cache(maxsize=4)
def _read(path: Path) -> dict[str, dict[str, Any]]:
    if not path.is_file():
        if path != DEFAULT_TABLE:
            raise FileNotFoundError(f"{TABLE_ENV}={path}: no such file")
        return {}
    try:
        data = json.loads(path.read_text())
        if data.get("format") != FORMAT:
            raise ValueError(f"format {data.get('format')!r}, this version reads {FORMAT}")
        entries = data["entries"]
        for key, entry in entries.items():
            theta = entry["theta"]
            if not (isinstance(theta, list) and all(isinstance(v, float) for v in theta)):
                raise ValueError(f"entry {key[:12]}: theta must be a list of floats")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"design table {path}: {exc}") from None
    return entries


def entries() -> dict[str, dict[str, Any]]:
    """The entries of the table in use (empty if it is off)."""
    path = table_path()
    return {} if path is None else dict(_read(path))


def lookup(key: str) -> np.ndarray | None:
    """The stored theta of the design ``key``, or None (not stored, or table off)."""
    path = table_path()
    if path is None:
        return None
    entry = _read(path).get(key)
    return None if entry is None else np.array(entry["theta"], dtype=float)


def record(key: str, theta, label: dict[str, Any]) -> None:
    """Remember a search this process ran (``searched``), for a rebuild of the table."""
    searched[key] = {"theta": [float(v) for v in np.asarray(theta).ravel()], **label}


def platform_fingerprint() -> dict[str, Any]:
    """What decides the last bits of a computation here: the numpy / scipy versions and
    the CPU features numpy dispatches on (OpenBLAS chooses its kernels by the same)."""
    features = np._core._multiarray_umath.__cpu_features__
    return {
        "machine": platform.machine(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "cpu_features": sorted(k for k, v in features.items() if v),
    }


def write(path: Path, entries: dict[str, dict[str, Any]]) -> None:
    """Write ``entries`` (key -> {theta, ...}) as the table at ``path``, with the platform
    they were searched on."""
    data = {
        "format": FORMAT,
        "platform": platform_fingerprint(),
        "entries": dict(sorted(entries.items())),
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    _read.cache_clear()
