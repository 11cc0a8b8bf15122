"""``lrmpc-monitor echo TOPIC``: messages as YAML-like text (or CSV), any message type.

Messages are introspected generically (``get_fields_and_field_types`` / ``__slots__`` of
the rosidl classes, the dataclass fields of rosbags' classes), so the output is what
``ros2 topic echo`` prints: nested fields, ``---`` between messages. A
``sensor_msgs/JointState`` (the project's named vectors) is shown as ``name: value unit``
pairs instead of three parallel arrays, with the stamp in seconds; ``--raw`` gives the
plain field view. ``--field`` selects channels / fields (fnmatch patterns, repeatable
or comma-separated); ``--csv`` prints one row per message under a header of the names.
"""

from __future__ import annotations

import array
import dataclasses
import fnmatch
import math
import sys
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from lrmpc_ros.apps.monitor import graph as G
from lrmpc_ros.apps.monitor import units as U
from lrmpc_ros.common.status import STATUS_NAMES

# ------------------------------------------------------------------------------------
# introspection (no ROS needed: works on any object shaped like a message)
# ------------------------------------------------------------------------------------


def field_names(msg: Any) -> list[str]:
    get = getattr(type(msg), "get_fields_and_field_types", None)
    if get is not None:
        return list(get().keys())
    if dataclasses.is_dataclass(msg):  # rosbags' message classes (constants are ClassVars)
        # ROS field names are lower case; UPPER_CASE ones are the constants
        return [
            f.name
            for f in dataclasses.fields(msg)
            if f.name != "__msgtype__" and f.name == f.name.lower()
        ]
    slots = getattr(type(msg), "__slots__", ())
    return [s.lstrip("_") for s in slots if not s.startswith("_check")]


def is_message(v: Any) -> bool:
    t = type(v)
    return hasattr(t, "get_fields_and_field_types") or (
        hasattr(v, "__dataclass_fields__") and hasattr(t, "__msgtype__")
    )


def is_sequence(v: Any) -> bool:
    if isinstance(v, (str, bytes)):
        return False
    if isinstance(v, np.ndarray):
        return v.ndim > 0
    return isinstance(v, (list, tuple, array.array))


def to_python(msg: Any) -> Any:
    """A message as nested dicts / lists / scalars (field order kept)."""
    if is_message(msg):
        return {f: to_python(getattr(msg, f)) for f in field_names(msg)}
    if is_sequence(msg):
        return [to_python(x) for x in list(msg)]
    if isinstance(msg, np.generic):
        return msg.item()
    if isinstance(msg, (bytes, bytearray)) and len(msg) == 1:  # a ROS 'byte' field
        return msg[0]
    return msg


def flatten(tree: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Nested dicts/lists -> [(dotted.path[i], scalar)], the CSV columns of a message."""
    out: list[tuple[str, Any]] = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.extend(flatten(v, f"{prefix}.{k}" if prefix else k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out.extend(flatten(v, f"{prefix}[{i}]"))
    else:
        out.append((prefix, tree))
    return out


def is_joint_state(msg: Any) -> bool:
    names = field_names(msg) if is_message(msg) else []
    return names[:2] == ["header", "name"] and "position" in names and "effort" in names


def stamp_seconds(stamp: Any) -> float:
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


# ------------------------------------------------------------------------------------
# selection and formatting
# ------------------------------------------------------------------------------------
def parse_fields(specs: Iterable[str] | None) -> list[str]:
    out: list[str] = []
    for s in specs or ():
        out.extend(p.strip() for p in s.split(",") if p.strip())
    return out


def selected(name: str, patterns: Sequence[str]) -> bool:
    if not patterns:
        return True
    for p in patterns:
        # * and ? are wildcards; brackets are literal (channel indices: x_meas[2])
        if name == p or fnmatch.fnmatchcase(name, p.replace("[", "[[]")):
            return True
        # a pattern naming a parent selects its children: "header" -> header.stamp.sec
        if name.startswith(p + ".") or name.startswith(p + "["):
            return True
    return False


def format_number(name: str, v: Any, precision: int = 6) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if U.is_integer_channel(name) and v.is_integer() and abs(v) < 2**53:
            text = str(int(v))
            key = U.split_channel(name)[0]
            if key == "status":
                text += f" ({STATUS_NAMES.get(int(v), '?')})"
            return text
        return repr(v) if precision <= 0 else f"{v:.{precision}g}"
    return str(v)


def joint_state_pairs(msg: Any) -> list[tuple[str, float]]:
    names = list(msg.name)
    vals = list(msg.position)
    return list(zip(names, (float(v) for v in vals), strict=False))


def format_joint_state(
    msg: Any, patterns: Sequence[str] = (), precision: int = 6, show_units: bool = True
) -> str:
    lines = [
        f"stamp: {stamp_seconds(msg.header.stamp):.9f}  # s",
        "frame_id: " + (msg.header.frame_id or "''"),
    ]
    pairs = [(n, v) for n, v in joint_state_pairs(msg) if selected(n, patterns)]
    if pairs:
        lines.append("channels:")
        w = max(len(n) for n, _ in pairs)
        for n, v in pairs:
            text = format_number(n, v, precision)
            note = []
            unit = U.unit_of(n) if show_units else ""
            if unit:
                note.append(unit)
            alias = U.alias_of(n)
            if alias:
                note.append(alias)
            suffix = f"  # {' '.join(note)}" if note else ""
            lines.append(f"  {n + ':':<{w + 1}} {text}{suffix}")
    elif patterns:
        lines.append("channels: {}  # none selected")
    extra = [f for f in ("velocity", "effort") if len(getattr(msg, f))]
    for f in extra:
        lines.append(f"{f}: {list(getattr(msg, f))}")
    return "\n".join(lines)


def _yaml_scalar(v: Any, precision: int) -> str:
    if isinstance(v, str):
        return repr(v) if (v == "" or v.strip() != v or ":" in v) else v
    if isinstance(v, bytes):
        return repr(v)
    if isinstance(v, float):
        return repr(v) if precision <= 0 else f"{v:.{precision}g}"
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def format_yaml(tree: Any, indent: int = 0, precision: int = 6, max_items: int = 64) -> str:
    pad = "  " * indent
    lines: list[str] = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            if isinstance(v, dict) and v:
                lines.append(f"{pad}{k}:")
                lines.append(format_yaml(v, indent + 1, precision, max_items))
            elif isinstance(v, list) and v and any(isinstance(x, (dict, list)) for x in v):
                lines.append(f"{pad}{k}:")
                inner = "  " * (indent + 1)
                for x in v[:max_items]:
                    sub = format_yaml(x, indent + 1, precision, max_items)
                    lines.append(
                        pad + "- " + sub[len(inner) :]
                        if sub.startswith(inner)
                        else pad + "- " + sub.lstrip()
                    )
                if len(v) > max_items:
                    lines.append(f"{pad}- '...' # {len(v) - max_items} more")
            elif isinstance(v, list):
                shown = ", ".join(_yaml_scalar(x, precision) for x in v[:max_items])
                more = f", ...]  # {len(v)} items" if len(v) > max_items else "]"
                lines.append(f"{pad}{k}: [{shown}{more}")
            elif isinstance(v, dict):
                lines.append(f"{pad}{k}: {{}}")
            else:
                lines.append(f"{pad}{k}: {_yaml_scalar(v, precision)}")
        return "\n".join(lines)
    return pad + _yaml_scalar(tree, precision)


def select_tree(tree: dict, patterns: Sequence[str]) -> dict:
    """Only the (dotted) fields matching ``patterns``, keeping the nesting."""
    if not patterns:
        return tree
    out: dict = {}
    for path, v in flatten(tree):
        if not selected(path, patterns):
            continue
        out[path] = v
    return out


def format_message(
    msg: Any,
    patterns: Sequence[str] = (),
    raw: bool = False,
    precision: int = 6,
    max_items: int = 64,
) -> str:
    if not raw and is_joint_state(msg):
        return format_joint_state(msg, patterns, precision)
    tree = to_python(msg)
    if patterns:
        return format_yaml(select_tree(tree, patterns), 0, precision, max_items)
    return format_yaml(tree, 0, precision, max_items)


# ---- CSV --------------------------------------------------------------------------------
def csv_columns(msg: Any, patterns: Sequence[str] = (), raw: bool = False) -> list[tuple[str, Any]]:
    if not raw and is_joint_state(msg):
        cols = [("stamp", stamp_seconds(msg.header.stamp))]
        cols += [(n, v) for n, v in joint_state_pairs(msg) if selected(n, patterns)]
        return cols
    return [(p, v) for p, v in flatten(to_python(msg)) if selected(p, patterns)]


def _csv_cell(v: Any, name: str = "") -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if name and U.is_integer_channel(name) and v.is_integer() and abs(v) < 2**53:
            return str(int(v))
        return repr(v)
    if isinstance(v, bool):
        return "1" if v else "0"
    s = str(v)
    if any(c in s for c in ',"\n'):
        s = '"' + s.replace('"', '""') + '"'
    return s


class CsvFormatter:
    """Header from the first message's names; later rows follow that header."""

    def __init__(self, patterns: Sequence[str] = (), raw: bool = False):
        self.patterns = list(patterns)
        self.raw = raw
        self.header: list[str] | None = None

    def lines(self, msg: Any) -> list[str]:
        cols = csv_columns(msg, self.patterns, self.raw)
        out = []
        if self.header is None:
            self.header = [n for n, _ in cols]
            out.append(",".join(_csv_cell(h) for h in self.header))
        d = dict(cols)
        out.append(",".join(_csv_cell(d.get(h), h) for h in self.header))
        return out


# ------------------------------------------------------------------------------------
# the command
# ------------------------------------------------------------------------------------
def add_arguments(p) -> None:
    p.add_argument("topic", help="topic name, e.g. /dg1/measurement")
    p.add_argument("--once", action="store_true", help="print one message and exit")
    p.add_argument("--count", type=int, default=0, help="exit after this many messages")
    p.add_argument("--csv", action="store_true", help="one CSV row per message, header first")
    p.add_argument(
        "--field",
        action="append",
        default=None,
        help="channels / fields to show (fnmatch patterns; repeatable or a,b)",
    )
    p.add_argument(
        "--raw",
        action="store_true",
        help="plain field view (as ros2 topic echo), also for JointState",
    )
    p.add_argument("--type", default=None, help="message type if the topic is not up yet")
    p.add_argument(
        "--precision", type=int, default=6, help="significant digits of floats (0: full repr)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the topic to appear (0: forever)",
    )
    p.add_argument(
        "--qos-durability",
        choices=("auto", "volatile"),
        default="auto",
        help="auto: transient-local when every publisher is (latched values and "
        "history are shown first, as ros2 topic echo); volatile: only new messages",
    )
    p.add_argument("--qos-depth", type=int, default=10, help="subscription depth (as ros2)")


def run(args, out=sys.stdout) -> int:
    topic = G.resolve_topic(args.topic)
    patterns = parse_fields(args.field)
    limit = 1 if args.once else max(0, args.count)
    with G.session(args.domain_id, args.discovery) as s:
        type_name = args.type
        if type_name is None:
            G.wait_for_graph(
                s, timeout_s=args.timeout if args.timeout > 0 else 1e9, want_topic=topic
            )
            types = G.topic_types(s.node, topic)
            if not types:
                if s.stop.stop:
                    return 130
                print(
                    f"lrmpc-monitor echo: no publisher of {topic} on domain {s.domain_id} "
                    f"after {args.timeout:g} s",
                    file=sys.stderr,
                )
                return 1
            type_name = types[0]
        try:
            cls = G.import_message(type_name)
        except ValueError as exc:
            print(f"lrmpc-monitor echo: {exc}", file=sys.stderr)
            return 1
        seen = [0]
        csv = CsvFormatter(patterns, args.raw) if args.csv else None

        def on_msg(msg) -> None:
            if limit and seen[0] >= limit:
                return
            seen[0] += 1
            if csv is not None:
                text = "\n".join(csv.lines(msg))
            else:
                text = format_message(msg, patterns, args.raw, args.precision) + "\n---"
            try:
                print(text, file=out, flush=True)
            except BrokenPipeError:  # `| head`
                s.stop.stop = True

        qos = G.adapted_qos(s.node, topic, depth=args.qos_depth, durability=args.qos_durability)
        s.node.create_subscription(cls, topic, on_msg, qos)
        while not s.stop.stop and not (limit and seen[0] >= limit):
            s.spin_once(0.1)
    return 0
