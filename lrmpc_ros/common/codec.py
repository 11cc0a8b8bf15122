"""Flat numeric rows and blocks of rows, as named channels (ROS-free, cached plans).

A *row* is a dict of scalars and arrays (one recorded control step); :class:`RowCodec`
turns it into channel names and float64 values and back: a scalar per plain name, an
array per indexed name (``x_meas[0]``, ``x_meas[1]``; shaped by its largest index + 1,
C order). A *block* stacks the rows of several steps along a new axis 0
(``k[0]``, ``k[1]``, ``x_meas[0,0]``, ...): controller_status and plant_truth are sent
so. :func:`plan` parses any such name list (also malformed ones, which stay plain), and
:func:`decode` / :func:`rows` read a message with it; the monitor, the recorder and the
report all read rows through this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

_plans: dict[tuple, list[tuple[str, int, tuple[int, ...] | None]]] = {}


def index_names(key: str, shape: tuple[int, ...]) -> list[str]:
    """Channel names of an array ``key`` of ``shape``, C order: ``x[0,0]``, ``x[0,1]``, ..."""
    if not shape:
        return [f"{key}[]"]
    return [f"{key}[{','.join(map(str, idx))}]" for idx in np.ndindex(*shape)]


class RowCodec:
    """dict row (scalars and arrays) <-> (names, values); names cached per layout."""

    def __init__(self) -> None:
        self._names: dict[tuple, list[str]] = {}

    def encode(self, row: dict[str, Any]) -> tuple[list[str], np.ndarray]:
        parts = []
        sig = []
        for key, v in row.items():
            if isinstance(v, (bool, int, float, np.floating, np.integer)) and not isinstance(
                v, np.ndarray
            ):
                parts.append(np.array([float(v)]))
                sig.append((key, None))
            else:
                a = np.asarray(v, dtype=float)
                parts.append(a.reshape(-1))
                sig.append((key, a.shape))
        sig_t = tuple(sig)
        names = self._names.get(sig_t)
        if names is None:
            names = []
            for key, shape in sig_t:
                names.extend([key] if shape is None else index_names(key, shape))
            self._names[sig_t] = names
        return names, np.concatenate(parts) if parts else np.zeros(0)

    def decode(self, names: Sequence[str], values: np.ndarray) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, start, shape in plan(names):
            if shape is None:
                out[name] = float(values[start])
            else:
                n = int(np.prod(shape)) if shape else 1
                out[name] = values[start : start + n].reshape(shape).copy()
        return out


# blocks of rows: per-step dicts stacked along a new axis 0 (status and truth messages)
def row_signature(row: dict[str, Any]) -> tuple:
    """((key, shape), ...) of a row: its layout. Computed for every row a node records:
    np.shape on a Python float costs ~1 us (an array is made), ~50 us for a status row,
    so floats and ints (most values) and arrays are read directly."""
    array = np.ndarray
    return tuple(
        (k, v.shape if type(v) is array else () if isinstance(v, float | int) else np.shape(v))
        for k, v in row.items()
    )


def stack_rows(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Rows of one layout -> a block: each key becomes an array with the step along axis 0."""
    return {key: np.array([r[key] for r in rows], dtype=float) for key in rows[0]}


def unstack_rows(block: dict[str, Any]) -> list[dict[str, Any]]:
    """Inverse of :func:`stack_rows`: scalars come back as float, arrays as arrays."""
    n = len(next(iter(block.values()))) if block else 0
    rows = []
    for j in range(n):
        rows.append(
            {key: (float(v[j]) if np.ndim(v) == 1 else np.array(v[j])) for key, v in block.items()}
        )
    return rows


def block_length(names: Sequence[str]) -> int:
    """Steps in a block message: the leading channels of its first key (``k[0]``, ``k[1]``..)."""
    if not names:
        return 0
    first = names[0]
    key = first[: first.index("[")] + "[" if "[" in first else first
    n = 0
    for name in names:
        if not name.startswith(key):
            break
        n += 1
    return n


class BlockWriter:
    """Collects per-step rows and emits them in blocks of ``every`` rows (or on a change
    of layout, or on :meth:`flush`); ``emit(first_t, names, values)`` publishes."""

    def __init__(self, every: int, emit) -> None:
        self.every = max(int(every), 1)
        self.emit = emit
        self.rows: list[dict[str, Any]] = []
        self.t0 = 0.0
        self._sig: tuple | None = None
        self._codec = RowCodec()
        self.last_add = 0.0

    def add(self, t: float, row: dict[str, Any], now: float = 0.0) -> None:
        sig = row_signature(row)
        if self.rows and sig != self._sig:
            self.flush()
        if not self.rows:
            self.t0 = t
        self._sig = sig
        self.rows.append(row)
        self.last_add = now
        if len(self.rows) >= self.every:
            self.flush()

    def flush(self) -> None:
        if not self.rows:
            return
        names, values = self._codec.encode(stack_rows(self.rows))
        self.rows = []
        self.emit(self.t0, names, values)


def plan(names: Sequence[str]) -> list[tuple[str, int, tuple[int, ...] | None]]:
    """How to read a message with channel ``names``: (key, first index, shape) per key,
    shape None for a scalar; a malformed indexed name stays a plain key. Cached."""
    key = tuple(names)
    p = _plans.get(key)
    if p is not None:
        return p
    out: list[tuple[str, int, tuple[int, ...] | None]] = []
    i, n = 0, len(key)
    while i < n:
        name = key[i]
        if not name.endswith("]") or "[" not in name:
            out.append((name, i, None))
            i += 1
            continue
        base = name[: name.index("[")]
        j = i
        shape: list[int] | None = None
        while j < n and key[j].startswith(base + "[") and key[j].endswith("]"):
            inner = key[j][len(base) + 1 : -1]
            try:
                idx = [int(s) for s in inner.split(",")] if inner else []
            except ValueError:
                break
            if shape is None:
                shape = [0] * len(idx)
            if len(idx) != len(shape):
                break
            shape = [max(a, b + 1) for a, b in zip(shape, idx, strict=True)]
            j += 1
        if j == i:  # not a well-formed index: a plain name with brackets
            out.append((name, i, None))
            i += 1
            continue
        out.append((base, i, tuple(shape or ())))
        i = j
    if len(_plans) > 256:
        _plans.clear()
    _plans[key] = out
    return out


def decode(names: Sequence[str], values) -> dict[str, np.ndarray | float]:
    v = np.asarray(values, dtype=float)
    out: dict[str, np.ndarray | float] = {}
    for key, start, shape in plan(names):
        if shape is None:
            out[key] = float(v[start])
        else:
            size = int(np.prod(shape)) if shape else 1
            if start + size > v.size:
                continue
            out[key] = v[start : start + size].reshape(shape)
    return out


def is_block(names: Sequence[str], first_key: str) -> bool:
    """A block message: its first channel is ``first_key[0]`` (not a plain ``first_key``)."""
    return bool(names) and names[0].startswith(first_key + "[")


def rows(names: Sequence[str], values, first_key: str) -> list[dict[str, np.ndarray | float]]:
    """Per-step dicts of a row or a block message (``first_key``: 'k' or 'step')."""
    d = decode(names, values)
    if not is_block(names, first_key):
        return [d]
    lead = d.get(first_key)
    if not isinstance(lead, np.ndarray) or lead.ndim != 1:
        return [d]
    n = lead.shape[0]
    out = []
    for j in range(n):
        r: dict[str, np.ndarray | float] = {}
        for key, a in d.items():
            if isinstance(a, np.ndarray) and a.ndim >= 1 and a.shape[0] == n:
                r[key] = float(a[j]) if a.ndim == 1 else a[j]
        out.append(r)
    return out
