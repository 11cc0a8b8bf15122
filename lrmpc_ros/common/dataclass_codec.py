"""Generic frozen-dataclass <-> named channels codec (the GP prediction on the wire).

A dataclass with arrays, flags, tuples and nested dataclasses is flattened (:func:`flatten`)
into channel names that describe its structure and can be read by a person
(``mean[0,1]``, ``valid:bool``, ``n_samples.0:int``, ``hyperparameters.0.kernel=se:str``,
``hyperparameters.0.__class__=...``); :class:`DataclassCodec` rebuilds an equal object from
the names alone (the decoding plan is cached per name list).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from lrmpc_ros.common.codec import _index_names

_TAGS = (":int", ":bool", ":none", ":str", ":empty", ":emptytuple")
_CLASS = "__class__"
_ALLOWED_MODULES = ("lrmpc_ros.", "plant_sim_node.", "droop_node.")


def _qualname(cls) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def flatten(obj: Any) -> tuple[list[str], list[float]]:
    """Names and float values describing ``obj`` (a dataclass) completely; see module doc."""
    names: list[str] = []
    values: list[float] = []
    _flatten_into(obj, "", names, values)
    return names, values


def _join(prefix: str, seg: str) -> str:
    return f"{prefix}.{seg}" if prefix else seg


def _flatten_into(v: Any, path: str, names: list[str], values: list[float]) -> None:
    nan = math.nan
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        names.append(f"{_join(path, _CLASS)}={_qualname(type(v))}")
        values.append(nan)
        for f in dataclasses.fields(v):
            _flatten_into(getattr(v, f.name), _join(path, f.name), names, values)
    elif v is None:
        names.append(f"{path}:none")
        values.append(nan)
    elif isinstance(v, (bool, np.bool_)):
        names.append(f"{path}:bool")
        values.append(1.0 if v else 0.0)
    elif isinstance(v, (int, np.integer)):
        names.append(f"{path}:int")
        values.append(float(v))
    elif isinstance(v, (float, np.floating)):
        names.append(path)
        values.append(float(v))
    elif isinstance(v, str):
        names.append(f"{path}={v}:str")
        values.append(nan)
    elif isinstance(v, np.ndarray):
        if v.size == 0:
            names.append(f"{path}={','.join(map(str, v.shape))}:empty")
            values.append(nan)
            return
        if v.dtype == np.bool_:
            tag = ":bool"
        elif np.issubdtype(v.dtype, np.integer):
            tag = ":int"
        elif v.dtype == np.float64:
            tag = ""
        else:
            raise TypeError(f"{path}: unsupported array dtype {v.dtype}")
        names.extend(n + tag for n in _index_names(path, v.shape))
        values.extend(np.ascontiguousarray(v, dtype=np.float64).reshape(-1).tolist())
    elif isinstance(v, (tuple, list)):
        if not v:
            names.append(f"{path}:emptytuple")
            values.append(nan)
        for i, e in enumerate(v):
            _flatten_into(e, _join(path, str(i)), names, values)
    else:
        raise TypeError(f"{path}: cannot encode {type(v).__name__}")


def _import_class(qualname: str, allowed: tuple[str, ...] = _ALLOWED_MODULES):
    mod, _, name = qualname.rpartition(".")
    if not (mod + ".").startswith(allowed):
        raise ValueError(f"refusing to build {qualname!r}: not a class of this project")
    cls = getattr(importlib.import_module(mod), name)
    if not dataclasses.is_dataclass(cls):
        raise ValueError(f"{qualname} is not a dataclass")
    return cls


class _Node:
    __slots__ = ("kind", "index", "payload", "children", "shape", "dtype")

    def __init__(self, kind: str):
        self.kind = kind  # data | tuple | float | int | bool | none | str | array | empty
        self.index = -1
        self.payload: Any = None
        self.children: dict = {}
        self.shape: tuple = ()
        self.dtype: Any = np.float64


def _parse_plan(names: tuple[str, ...], allowed: tuple[str, ...] = _ALLOWED_MODULES) -> _Node:
    root = _Node("data")
    for i, full in enumerate(names):
        tag = ""
        for t in _TAGS:
            if full.endswith(t):
                tag, full = t[1:], full[: -len(t)]
                break
        payload = None
        if "=" in full:
            full, payload = full.split("=", 1)
        idx = None
        if full.endswith("]") and "[" in full:
            full, inner = full[:-1].split("[", 1)
            idx = tuple(int(s) for s in inner.split(",")) if inner else ()
        segs = full.split(".") if full else []
        if segs and segs[-1] == _CLASS:
            parent = _walk(root, segs[:-1])
            parent.kind = "data"
            parent.payload = _import_class(payload, allowed)
            continue
        node = _walk(root, segs)
        if idx is not None:
            if node.kind != "array":
                node.kind, node.index = "array", i
                node.dtype = {"bool": np.bool_, "int": np.int64}.get(tag, np.float64)
                node.shape = tuple(0 for _ in idx)
            node.shape = tuple(max(a, b + 1) for a, b in zip(node.shape, idx, strict=True))
        elif tag == "empty":
            node.kind = "empty"
            node.shape = tuple(int(s) for s in payload.split(",")) if payload else (0,)
        elif tag == "emptytuple":
            node.kind = "tuple"
        elif tag == "str":
            node.kind, node.payload = "str", payload
        else:
            node.kind, node.index = (tag or "float"), i
    return root


def _walk(root: _Node, segs: list[str]) -> _Node:
    node = root
    for s in segs:
        child = node.children.get(s)
        if child is None:
            child = _Node("tuple" if s.isdigit() else "data")
            node.children[s] = child
        if s.isdigit() and node.kind == "data" and node.payload is None:
            node.kind = "tuple"
        node = child
    return node


def _build(node: _Node, v: np.ndarray) -> Any:
    k = node.kind
    if k == "float":
        return float(v[node.index])
    if k == "int":
        return int(v[node.index])
    if k == "bool":
        return bool(v[node.index])
    if k == "none":
        return None
    if k == "str":
        return node.payload
    if k == "array":
        n = int(np.prod(node.shape)) if node.shape else 1
        a = v[node.index : node.index + n].astype(node.dtype).reshape(node.shape)
        a.flags.writeable = False
        return a
    if k == "empty":
        a = np.zeros(node.shape)
        a.flags.writeable = False
        return a
    if k == "tuple":
        return tuple(_build(node.children[str(i)], v) for i in range(len(node.children)))
    cls = node.payload
    if cls is None:
        raise ValueError("flattened object without a __class__ channel")
    return cls(**{name: _build(c, v) for name, c in node.children.items()})


def _builder(node: _Node):
    """A closure ``f(values) -> object`` for a parsed plan (the fast path of _build)."""
    k = node.kind
    i = node.index
    if k == "float":
        return lambda v: float(v[i])
    if k == "int":
        return lambda v: int(v[i])
    if k == "bool":
        return lambda v: bool(v[i])
    if k in ("none", "str", "empty"):
        return lambda v: _build(node, v)
    if k == "array":
        shape, dtype = node.shape, node.dtype
        n = int(np.prod(shape)) if shape else 1

        def b_array(v):
            a = v[i : i + n].astype(dtype).reshape(shape)
            a.flags.writeable = False
            return a

        return b_array
    if k == "tuple":
        parts = [_builder(node.children[str(j)]) for j in range(len(node.children))]
        return lambda v: tuple([p(v) for p in parts])
    cls = node.payload
    if cls is None:
        raise ValueError("flattened object without a __class__ channel")
    items = [(name, _builder(c)) for name, c in node.children.items()]
    return lambda v: cls(**{name: p(v) for name, p in items})


class DataclassCodec:
    """Generic dataclass <-> (names, values) with a decoding plan cached per name list."""

    def __init__(self, allowed_modules: tuple[str, ...] = _ALLOWED_MODULES) -> None:
        self._plans: dict[tuple, Any] = {}
        self._last: tuple[Any, Any] = (None, None)
        self.allowed = tuple(allowed_modules)  # classes are only built from these packages

    def decode(self, names: Sequence[str], values: np.ndarray) -> Any:
        last_names, build = self._last
        if last_names is None or len(last_names) != len(names) or last_names != names:
            key = tuple(names)
            build = self._plans.get(key)
            if build is None:
                if len(self._plans) > 64:
                    self._plans.clear()
                build = _builder(_parse_plan(key, self.allowed))
                self._plans[key] = build
            self._last = (list(names), build)
        return build(values)


class _Mismatch(Exception):
    pass


def _compile(v: Any):
    """(size, writer) for an object shaped like ``v``: writer(obj, out, off) fills values.

    The writer checks that ``obj`` has the same structure (types, shapes, strings) and
    raises _Mismatch otherwise, so the cached names stay valid.
    """
    nan = math.nan
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        cls = type(v)
        parts = [(f.name, *_compile(getattr(v, f.name))) for f in dataclasses.fields(v)]
        size = 1 + sum(p[1] for p in parts)

        def w_data(o, out, off):
            if type(o) is not cls:
                raise _Mismatch
            out[off] = nan
            off += 1
            for name, n, wr in parts:
                wr(getattr(o, name), out, off)
                off += n

        return size, w_data
    if v is None:

        def w_none(o, out, off):
            if o is not None:
                raise _Mismatch
            out[off] = nan

        return 1, w_none
    if isinstance(v, (bool, np.bool_)):

        def w_bool(o, out, off):
            if not isinstance(o, (bool, np.bool_)):
                raise _Mismatch
            out[off] = 1.0 if o else 0.0

        return 1, w_bool
    if isinstance(v, (int, np.integer)):

        def w_int(o, out, off):
            if isinstance(o, bool) or not isinstance(o, (int, np.integer)):
                raise _Mismatch
            out[off] = o

        return 1, w_int
    if isinstance(v, (float, np.floating)):

        def w_float(o, out, off):
            if not isinstance(o, (float, np.floating)):
                raise _Mismatch
            out[off] = o

        return 1, w_float
    if isinstance(v, str):

        def w_str(o, out, off):
            if o != v:
                raise _Mismatch
            out[off] = nan

        return 1, w_str
    if isinstance(v, np.ndarray):
        shape, dtype, n = v.shape, v.dtype, max(v.size, 1)

        def w_array(o, out, off):
            if not isinstance(o, np.ndarray) or o.shape != shape or o.dtype != dtype:
                raise _Mismatch
            if o.size:
                out[off : off + n] = o.reshape(-1)
            else:
                out[off] = nan

        return n, w_array
    if isinstance(v, (tuple, list)):
        typ = type(v)
        if not v:

            def w_empty(o, out, off):
                if type(o) is not typ or o:
                    raise _Mismatch
                out[off] = nan

            return 1, w_empty
        parts = [_compile(e) for e in v]
        size = sum(p[0] for p in parts)
        m = len(v)

        def w_seq(o, out, off):
            if type(o) is not typ or len(o) != m:
                raise _Mismatch
            for e, (n, wr) in zip(o, parts, strict=True):
                wr(e, out, off)
                off += n

        return size, w_seq
    raise TypeError(f"cannot encode {type(v).__name__}")


class DataclassEncoder:
    """:func:`flatten` with the names cached: per object only the values are gathered."""

    def __init__(self) -> None:
        self._plan = None  # (names, size, writer)

    def encode(self, obj: Any) -> tuple[list[str], np.ndarray]:
        plan = self._plan
        if plan is not None:
            names, size, writer = plan
            out = np.empty(size)
            try:
                writer(obj, out, 0)
                return names, out
            except _Mismatch:
                pass
        names, values = flatten(obj)
        size, writer = _compile(obj)
        if size != len(names):  # pragma: no cover - the two walks must agree
            raise AssertionError("flatten/compile disagree")
        self._plan = (names, size, writer)
        return names, np.asarray(values, dtype=float)


# The estimate message: channel 0 is "step" (the step k+1 the estimate is FOR), then the
# flattened prediction; a step without an estimate has the single extra channel "none".
class EstimateEncoder:
    """The estimate message's (names, values): channel "step", then the prediction."""

    def __init__(self) -> None:
        self._enc = DataclassEncoder()
        self._names: tuple[list[str] | None, list[str]] = (None, [])

    def encode(self, step_for: int, est: Any) -> tuple[list[str], np.ndarray]:
        if est is None:
            return ["step", "none"], np.array([float(step_for), math.nan])
        names, values = self._enc.encode(est)
        if self._names[0] is not names:
            self._names = (names, ["step"] + names)
        return self._names[1], np.concatenate(([float(step_for)], values))


def encode_estimate(step_for: int, est: Any) -> tuple[list[str], np.ndarray]:
    """One-off encoding (nodes keep an :class:`EstimateEncoder`)."""
    return EstimateEncoder().encode(step_for, est)
