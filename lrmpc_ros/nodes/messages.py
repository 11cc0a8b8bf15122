"""Topic names, channel layouts and conversions between the cores' objects and messages.

Only standard message types are used. Named, stamped numeric vectors travel as
``sensor_msgs/JointState``: ``header.stamp`` = simulated time, ``header.frame_id`` = the
frame of the values (``dg1/dq``: synchronous dq frame of DG 1), ``name[i]`` = channel
name, ``position[i]`` = its value (float64, so every number crosses the wire bit for bit;
integers are exact below 2^53). ``velocity`` and ``effort`` are empty. The layouts and
units are tabulated in docs/ros.md.

The GP prediction (a frozen dataclass with arrays, flags, tuples and nested dataclasses)
is flattened generically (:func:`flatten`) into channel names that describe its structure
and can be read by a person (``mean[0,1]``, ``valid:bool``, ``n_samples.0:int``,
``hyperparameters.0.kernel=se:str``, ``hyperparameters.0.__class__=...``);
:func:`unflatten` rebuilds an equal object from the names alone (the decoding plan is
cached per name list). The controller-status message carries the recorded row of the
step, built by the same ``controller_row`` as in-process.
"""

from __future__ import annotations

import array
import dataclasses
import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

# ------------------------------------------------------------------------------------
# topics
# ------------------------------------------------------------------------------------
MEASUREMENT = "measurement"  # relative: /<dg>/measurement
ESTIMATE = "gp_estimate"
COMMAND = "command"
STATUS = "controller_status"
REFERENCE = "reference"
TRUTH = "plant_truth"
BUS_TRUTH = "/plant/bus_truth"  # network scenarios: per bus v_dq, PLL f, abc (blocks)
CLOCK = "/clock"
START = "/plant/start"
DONE = "/plant/done"
DIAGNOSTICS = "/diagnostics"


def dg_topic(dg: str, name: str) -> str:
    return f"/{dg}/{name}"


# ------------------------------------------------------------------------------------
# channels
# ------------------------------------------------------------------------------------
MEASUREMENT_CHANNELS = ["step", "t", "v_d", "v_q", "i_fd", "i_fq", "i_od", "i_oq", "theta"]
COMMAND_CHANNELS = ["step", "u_d", "u_q"]
#: a DG under droop control: the command also carries the frame frequency f [Hz] of step k
COMMAND_CHANNELS_F = ["step", "u_d", "u_q", "f"]
REFERENCE_CHANNELS = ["v_d", "v_q"]  # optional third: "omega" [rad/s]
#: the droop node's reference of step k (lockstep): r, omega [rad/s], f [Hz] and its P, Q
DROOP_REFERENCE_CHANNELS = ["step", "v_d", "v_q", "omega", "f", "p", "q", "p_filt", "q_filt"]

_NS = 1_000_000_000


def stamp(t: float) -> Time:
    ns = int(round(t * _NS))
    return Time(sec=ns // _NS, nanosec=ns % _NS)


def stamp_seconds(st: Time) -> float:
    return st.sec + st.nanosec * 1e-9


def _as_double_array(values) -> array.array:
    a = np.ascontiguousarray(values, dtype=np.float64)
    return array.array("d", a.tobytes())


def values_of(msg: JointState) -> np.ndarray:
    """The position array of a JointState as float64 (zero-copy view)."""
    return np.frombuffer(msg.position, dtype=np.float64)


class JointStateWriter:
    """Reuses one JointState per publisher (publish serialises it immediately)."""

    def __init__(self, frame_id: str, names: Sequence[str] | None = None):
        self.msg = JointState()
        self.msg.header.frame_id = frame_id
        if names is not None:
            self.msg.name = list(names)
        self._names_key: tuple | None = None

    def fill(self, t: float, values, names: Sequence[str] | None = None) -> JointState:
        m = self.msg
        m.header.stamp = stamp(t)
        if names is not None and names is not m.name:
            m.name = names if isinstance(names, list) else list(names)
        m.position = _as_double_array(values)
        return m


# ------------------------------------------------------------------------------------
# measurement / command / reference
# ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeasurementView:
    """What a DG node gets from /<dg>/measurement (the plant's Measurement, rebuilt)."""

    k: int
    t: float
    v_dq: np.ndarray
    i_f_dq: np.ndarray
    i_o_dq: np.ndarray
    theta: float

    @property
    def x(self) -> np.ndarray:
        return np.concatenate([self.v_dq, self.i_f_dq])


def measurement_values(m) -> np.ndarray:
    """Channel values of a plant Measurement in MEASUREMENT_CHANNELS order."""
    return np.concatenate(([float(m.k), m.t], m.v_dq, m.i_f_dq, m.i_o_dq, [m.theta]))


def decode_measurement(msg: JointState) -> MeasurementView:
    v = values_of(msg)
    if msg.name[:1] != ["step"] or len(v) != len(MEASUREMENT_CHANNELS):
        raise ValueError(f"measurement layout {list(msg.name)} != {MEASUREMENT_CHANNELS}")
    v = v.copy()
    return MeasurementView(int(v[0]), float(v[1]), v[2:4], v[4:6], v[6:8], float(v[8]))


def decode_command(msg: JointState) -> tuple[int, np.ndarray, float | None]:
    """(step, u, f): f [Hz] the DG's frame frequency of that step, None without droop."""
    v = values_of(msg)
    if len(v) == 3:
        return int(v[0]), v[1:3].copy(), None
    if len(v) == 4 and msg.name[3:4] == ["f"]:
        return int(v[0]), v[1:3].copy(), float(v[3])
    raise ValueError(
        f"command layout {list(msg.name)} != {COMMAND_CHANNELS} or {COMMAND_CHANNELS_F}"
    )


@dataclass(frozen=True)
class DroopReference:
    """One step of the droop node (/<dg>/reference with a ``step`` channel)."""

    k: int
    r: np.ndarray  # [v*_d, v*_q] [V]
    omega: float  # [rad/s]
    f_hz: float  # [Hz]
    extras: dict  # p, q, p_filt, q_filt [W, var] for the recorded row

    @property
    def row(self) -> dict[str, float]:
        return {**self.extras, "f_hz": self.f_hz}


def droop_reference_values(k: int, d) -> list[float]:
    """Channel values (DROOP_REFERENCE_CHANNELS) of a droop core output ``d``."""
    return [
        float(k),
        float(d.v_ref[0]),
        float(d.v_ref[1]),
        float(d.omega),
        float(d.f_hz),
        float(d.p),
        float(d.q),
        float(d.p_filtered),
        float(d.q_filtered),
    ]


def decode_droop_reference(msg: JointState) -> DroopReference:
    v = values_of(msg)
    if list(msg.name) != DROOP_REFERENCE_CHANNELS:
        raise ValueError(f"droop reference layout {list(msg.name)} != {DROOP_REFERENCE_CHANNELS}")
    v = v.copy()
    if not np.all(np.isfinite(v)):
        raise ValueError(f"reference must be finite, got {v.tolist()}")
    return DroopReference(
        int(v[0]),
        v[1:3],
        float(v[3]),
        float(v[4]),
        {"p": float(v[5]), "q": float(v[6]), "p_filt": float(v[7]), "q_filt": float(v[8])},
    )


def decode_reference(msg: JointState) -> tuple[np.ndarray, float | None]:
    """(r = [v_d*, v_q*], omega or None); ValueError on a bad message."""
    vals = dict(zip(msg.name, values_of(msg).tolist(), strict=False))
    try:
        r = np.array([vals["v_d"], vals["v_q"]], dtype=float)
    except KeyError:
        raise ValueError(f"reference needs channels v_d, v_q; got {list(msg.name)}") from None
    omega = vals.get("omega")
    if not np.all(np.isfinite(r)) or (omega is not None and not math.isfinite(omega)):
        raise ValueError(f"reference must be finite, got {vals}")
    return r, omega


# ------------------------------------------------------------------------------------
# recorded rows (controller_status): flat dict of scalars and arrays
# ------------------------------------------------------------------------------------
def _index_names(key: str, shape: tuple[int, ...]) -> list[str]:
    if not shape:
        return [f"{key}[]"]
    return [f"{key}[{','.join(map(str, idx))}]" for idx in np.ndindex(*shape)]


class RowCodec:
    """dict row (scalars and arrays) <-> (names, values); names cached per layout."""

    def __init__(self) -> None:
        self._names: dict[tuple, list[str]] = {}
        self._plans: dict[tuple, list[tuple[str, int, tuple | None]]] = {}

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
                names.extend([key] if shape is None else _index_names(key, shape))
            self._names[sig_t] = names
        return names, np.concatenate(parts) if parts else np.zeros(0)

    def decode(self, names: Sequence[str], values: np.ndarray) -> dict[str, Any]:
        key = tuple(names)
        plan = self._plans.get(key)
        if plan is None:
            plan = _row_plan(key)
            self._plans[key] = plan
        out: dict[str, Any] = {}
        for name, start, shape in plan:
            if shape is None:
                out[name] = float(values[start])
            else:
                n = int(np.prod(shape)) if shape else 1
                out[name] = values[start : start + n].reshape(shape).copy()
        return out


# blocks of rows: per-step dicts stacked along a new axis 0 (status and truth messages)
def row_signature(row: dict[str, Any]) -> tuple:
    return tuple((k, np.shape(v)) for k, v in row.items())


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


def _row_plan(names: tuple[str, ...]) -> list[tuple[str, int, tuple | None]]:
    plan: list[tuple[str, int, tuple | None]] = []
    i = 0
    while i < len(names):
        n = names[i]
        if "[" not in n:
            plan.append((n, i, None))
            i += 1
            continue
        key = n[: n.index("[")]
        j = i
        last = None
        while j < len(names) and names[j].startswith(key + "["):
            last = names[j]
            j += 1
        inner = last[len(key) + 1 : -1]
        shape = tuple(int(s) + 1 for s in inner.split(",")) if inner else ()
        plan.append((key, i, shape))
        i = j
    return plan


# ------------------------------------------------------------------------------------
# generic dataclass codec (GP prediction)
# ------------------------------------------------------------------------------------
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


def decode_estimate(msg: JointState, codec: DataclassCodec) -> tuple[int, Any]:
    v = values_of(msg)
    names = msg.name
    if not names or names[0] != "step":
        raise ValueError("estimate message must start with channel 'step'")
    step = int(v[0])
    if len(names) == 2 and names[1] == "none":
        return step, None
    return step, codec.decode(names[1:], v[1:])
