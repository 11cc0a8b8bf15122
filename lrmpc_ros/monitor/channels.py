"""Decode the channel names of a JointState into named arrays (ROS-free, cached plans).

``['k', 't', 'x_meas[0]', 'x_meas[1]', ...]`` is one row (a scalar per plain name, an
array per indexed name, shaped by its largest index + 1). A *block* of rows (several steps
in one message, as controller_status and plant_truth are sent) indexes every channel by
the step first: ``['k[0]', 'k[1]', ..., 'x_meas[0,0]', ...]``; :func:`decode` returns the
arrays with the step along axis 0 and :func:`rows` splits them into per-step dicts.
Names of the same key must be contiguous and in C order (as RowCodec writes them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_plans: dict[tuple, list[tuple[str, int, tuple[int, ...] | None]]] = {}


def plan(names: Sequence[str]) -> list[tuple[str, int, tuple[int, ...] | None]]:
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
