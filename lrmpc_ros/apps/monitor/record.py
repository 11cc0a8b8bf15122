"""rosbag2 recording in MCAP through the rosbags library (``lrmpc-monitor record``).

    lrmpc-monitor record --out run1.bag                  # every topic, as they appear
    lrmpc-monitor record --out run1.bag /dg1/measurement /dg1/controller_status

The bag is a rosbag2 directory (``metadata.yaml`` + ``<name>.mcap``, bag version 9,
storage ``mcap``) that ``ros2 bag info/play``, Foxglove Studio and PlotJuggler open: every
message is stored as received (serialized CDR, no re-encoding), each topic with the
message definition of its type from rosbags' ROS 2 Jazzy typestore (a type not in the
store is read from the installed ``share/<pkg>/msg/<Type>.msg``; its RIHS01 hash is
checked against the one the publishers announce) and the QoS its publishers offer. The
log time of a message is its arrival time (system clock, as ``ros2 bag record``).

Subscriptions match every publisher: reliable if all publishers are, transient-local if
all are (so latched values such as /plant/done and the history that the project's
RECORD-QoS writers keep are recorded even if the recorder joins late).

Run metadata: while recording, the recorder asks ``plant_sim`` and every ``lrmpc`` node
for their parameters (scenario, seed, controller; the standard GetParameters service)
and stores them with the scenario's metric settings in the bag's ``custom_data``
(``lrmpc_ros.run``, JSON), so ``lrmpc-report BAG`` needs nothing but the bag.

Closing: SIGINT/SIGTERM end the loop and the bag is closed in a ``finally`` (the last
chunk, the MCAP summary and metadata.yaml written), so nothing received is lost. A
SIGKILL leaves the messages of the unfinished chunk (up to 1 MiB) unwritten and the file
without its index.

For ``lrmpc-launch --record``: :class:`BagWriter` is the writer alone (thread-unsafe,
call it from the spinning thread), :class:`Recorder` subscribes on any node you give it,
and :class:`BagTap` implements the orchestrator's Tap protocol.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import sys
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.monitor import graph as G
from lrmpc_ros.apps.results.record import scenario_metrics

RUN_META_KEY = "lrmpc_ros.run"

_typestore_cache: dict[str, Any] = {}


def jazzy_typestore():
    ts = _typestore_cache.get("jazzy")
    if ts is None:
        from rosbags.typesys import Stores, get_typestore

        ts = _typestore_cache["jazzy"] = get_typestore(Stores.ROS2_JAZZY)
    return ts


def _msg_file(msgtype: str) -> Path | None:
    """``share/<pkg>/msg/<Type>.msg`` of an installed message package, or None."""
    pkg, _, name = msgtype.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)  # the venv's share/ (ROS wheels, no AMENT_PREFIX_PATH)
    for prefix in prefixes:
        p = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if p.is_file():
            return p
    return None


_PRIMITIVES = {
    "bool",
    "byte",
    "char",
    "float32",
    "float64",
    "int8",
    "uint8",
    "int16",
    "uint16",
    "int32",
    "uint32",
    "int64",
    "uint64",
    "string",
    "wstring",
}


def ensure_type(typestore, msgtype: str, _depth: int = 0) -> None:
    """Register ``msgtype`` (and what it uses) from its installed .msg if the store lacks it."""
    from rosbags.typesys import get_types_from_msg

    if msgtype in typestore.fielddefs:
        return
    if _depth > 16:
        raise ValueError(f"type {msgtype}: nesting too deep")
    path = _msg_file(msgtype)
    if path is None:
        raise ValueError(
            f"type {msgtype} is neither in the ROS 2 Jazzy typestore nor installed as a .msg file"
        )
    text = path.read_text()
    pkg = msgtype.split("/")[0]
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line.split()[0]:
            continue
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        base = base.split("<=")[0]
        if base in _PRIMITIVES or base.startswith(("string<", "wstring<")):
            continue
        if base == "Header":
            dep = "std_msgs/msg/Header"
        elif "/" in base:
            a, b = base.split("/", 1)
            dep = f"{a}/msg/{b}" if "/" not in b else base
        else:
            dep = f"{pkg}/msg/{base}"
        ensure_type(typestore, dep, _depth + 1)
    typestore.register(get_types_from_msg(text, msgtype))


def rosbags_qos(profile) -> Any:
    """rclpy QoSProfile -> rosbags Qos (what the bag stores as offered_qos_profiles)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    def t(d) -> QosTime:
        ns = int(getattr(d, "nanoseconds", 0))
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    def enum(cls, v, default):
        try:
            return cls(int(getattr(v, "value", v)))
        except ValueError:
            return default

    return Qos(
        history=enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=t(profile.deadline),
        lifespan=t(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=t(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class BagWriter:
    """A rosbag2 (MCAP) being written: topics added lazily, closed exactly once."""

    def __init__(self, path: str | Path, typestore=None):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self.path = Path(path)
        self.typestore = typestore or jazzy_typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        # zstd per MCAP chunk (as ros2 bag's mcap plugin with its zstd presets): the file
        # stays indexed and seekable, any MCAP reader decompresses it
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._conns: dict[tuple[str, str], Any] = {}
        self.counts: Counter = Counter()
        self.closed = False
        self.run_meta: dict[str, Any] = {}

    def add_topic(self, topic: str, msgtype: str, qos_profiles: Sequence = ()) -> None:
        """Register a topic (ValueError if its type cannot be described)."""
        key = (topic, msgtype)
        if key in self._conns:
            return
        ensure_type(self.typestore, msgtype)
        self._conns[key] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos_profiles)
        )

    def has_topic(self, topic: str, msgtype: str) -> bool:
        return (topic, msgtype) in self._conns

    def type_hash(self, msgtype: str) -> str:
        return self.typestore.hash_rihs01(msgtype)

    def write(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None:
        if self.closed:
            return
        conn = self._conns.get((topic, msgtype))
        if conn is None:
            self.add_topic(topic, msgtype)
            conn = self._conns[(topic, msgtype)]
        self._writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1

    def set_run_meta(self, **values: Any) -> None:
        """Merged into custom_data['lrmpc_ros.run'] (JSON) at close."""
        self.run_meta.update(values)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.run_meta:
            self._writer.set_custom_data(RUN_META_KEY, json.dumps(self.run_meta, sort_keys=True))
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_run_meta(path: str | Path) -> dict[str, Any]:
    """custom_data['lrmpc_ros.run'] of a bag written here ({} if absent)."""
    import yaml

    meta = Path(path) / "metadata.yaml"
    if not meta.is_file():
        return {}
    info = yaml.safe_load(meta.read_text()).get("rosbag2_bagfile_information", {})
    raw = (info.get("custom_data") or {}).get(RUN_META_KEY)
    return json.loads(raw) if raw else {}


# ------------------------------------------------------------------------------------
# the ROS side
# ------------------------------------------------------------------------------------
def _hash_text(h) -> str | None:
    """TypeHash of an endpoint -> 'RIHS01_<hex>' (None if unknown)."""
    if h is None:
        return None
    if isinstance(h, str):
        return h if h.startswith("RIHS") and h.strip("RIHS0123456789_").strip("0") else None
    value = getattr(h, "value", None)
    if not value or not any(value):
        return None
    return f"RIHS{int(getattr(h, 'version', 1)):02d}_" + bytes(value).hex()


class Recorder:
    """Subscribes (raw) to the selected topics of the graph on ``node`` and writes them.

    ``topics``: exact names (None: every topic); ``exclude``: a regex of names to skip.
    Call :meth:`scan` periodically (new topics, new nodes to ask for run metadata).
    """

    def __init__(
        self,
        node,
        writer: BagWriter,
        topics: Iterable[str] | None = None,
        exclude: str | None = None,
        run_meta: bool = True,
        log=None,
    ):
        self.node = node
        self.writer = writer
        self.topics = (
            None if topics is None else {t if t.startswith("/") else "/" + t for t in topics}
        )
        self.exclude = re.compile(exclude) if exclude else None
        self.subs: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        self.log = log or (lambda text: print(f"lrmpc-monitor record: {text}", file=sys.stderr))
        self._meta_enabled = run_meta
        self._asked: dict[str, Any] = {}
        self._own = (node.get_name(), node.get_namespace())

    def wanted(self, name: str) -> bool:
        if self.topics is not None:
            return name in self.topics
        if self.exclude is not None and self.exclude.search(name):
            return False
        return True

    def scan(self) -> None:
        for name, types in self.node.get_topic_names_and_types():
            if name in self.subs or name in self.skipped or not self.wanted(name):
                continue
            infos = [
                i
                for i in self.node.get_publishers_info_by_topic(name)
                if (i.node_name, i.node_namespace) != self._own
            ]
            if not infos:
                continue  # no publisher (yet): nothing to record, look again later
            msgtype = types[0]
            try:
                cls = G.import_message(msgtype)
                self.writer.add_topic(name, msgtype, [rosbags_qos(i.qos_profile) for i in infos])
            except Exception as exc:  # noqa: BLE001 - skip the topic, record the rest
                self.skipped[name] = str(exc)
                self.log(f"skipping {name} [{msgtype}]: {exc}")
                continue
            live = {_hash_text(i.topic_type_hash) for i in infos} - {None}
            if live and self.writer.type_hash(msgtype) not in live:
                self.log(
                    f"warning: {name}: the publishers' type hash {sorted(live)} differs "
                    f"from the Jazzy definition of {msgtype} stored in the bag"
                )
            qos = G.adapted_qos(self.node, name, depth=1000)
            self.subs[name] = self.node.create_subscription(
                cls, name, self._writer_cb(name, msgtype), qos, raw=True
            )
        if self._meta_enabled:
            self._ask_parameters()

    def _writer_cb(self, topic: str, msgtype: str):
        write = self.writer.write
        now = time.time_ns

        def cb(data: bytes) -> None:
            write(topic, msgtype, data, now())

        return cb

    # ---- run metadata from the nodes' parameters ------------------------------------
    _PARAMS = {"plant_sim": ("scenario", "seed", "mode"), "lrmpc": ("controller",)}

    def _ask_parameters(self) -> None:
        from rcl_interfaces.srv import GetParameters

        for name, ns in self.node.get_node_names_and_namespaces():
            want = self._PARAMS.get(name)
            fqn = ns.rstrip("/") + "/" + name
            if want is None or fqn in self._asked:
                continue
            client = self.node.create_client(GetParameters, f"{fqn}/get_parameters")
            if not client.service_is_ready():
                self.node.destroy_client(client)
                continue
            fut = client.call_async(GetParameters.Request(names=list(want)))
            self._asked[fqn] = (client, fut, name, ns, want)
        for fqn, entry in list(self._asked.items()):
            if entry is None:
                continue
            client, fut, name, ns, want = entry
            if not fut.done():
                continue
            self._asked[fqn] = None
            self.node.destroy_client(client)
            try:
                vals = [_param_value(v) for v in fut.result().values]
            except Exception:  # noqa: BLE001 - the node went away
                continue
            got = dict(zip(want, vals, strict=False))
            if name == "plant_sim":
                self._plant_meta(got)
            elif name == "lrmpc":
                ctl = dict(self.writer.run_meta.get("controllers", {}))
                ctl[ns.strip("/") or "dg1"] = got.get("controller")
                self.writer.set_run_meta(controllers=ctl)

    def _plant_meta(self, got: dict[str, Any]) -> None:
        scen = got.get("scenario")
        meta: dict[str, Any] = {
            "scenario_param": scen,
            "seed": got.get("seed"),
            "plant_mode": got.get("mode"),
        }
        try:
            # here only: most monitor commands never load a scenario (YAML, the plant core)
            from plant_sim_node.scenario import load_scenario

            sc = load_scenario(scen)
            meta.update(scenario_meta(sc))
        except Exception as exc:  # noqa: BLE001 - keep what we know
            self.log(
                f"scenario {scen!r} not loadable here ({exc}); lrmpc-report will need --scenario"
            )
        self.writer.set_run_meta(**meta)

    def pending_meta(self) -> bool:
        return any(v is not None for v in self._asked.values())


def scenario_meta(sc) -> dict[str, Any]:
    """The scenario part of RunRecord.meta, its length and its DGs (lrmpc-report reads it)."""
    return {
        "scenario": sc.name,
        **scenario_metrics(sc),
        "n_steps": int(sc.n_steps),
        "dgs": list(sc.dg_names),
    }


def _param_value(pv) -> Any:
    """rcl_interfaces/ParameterValue -> Python value."""
    from rcl_interfaces.msg import ParameterType as T

    t = pv.type
    return {
        T.PARAMETER_BOOL: lambda: pv.bool_value,
        T.PARAMETER_INTEGER: lambda: pv.integer_value,
        T.PARAMETER_DOUBLE: lambda: pv.double_value,
        T.PARAMETER_STRING: lambda: pv.string_value,
    }.get(t, lambda: None)()


class BagTap:
    """The orchestrator's Tap (lrmpc_ros.apps.orchestrator.collector_node.Tap) writing a bag.

    ``topics()`` names what the orchestrator should tap besides controller_status and
    plant_truth (lrmpc-report needs /plant/done); ``write(topic, msgtype, data, t_ns)``
    stores one serialized message; ``set_run_meta(...)`` the RunRecord meta and timing.
    """

    def __init__(self, path: str | Path, topics: Iterable[tuple[str, str]] = (), **run_meta: Any):
        self.writer = BagWriter(path)
        self._topics = list(topics)
        if run_meta:
            self.writer.set_run_meta(**run_meta)

    @classmethod
    def for_run(
        cls, path: str | Path, scenario, controller: str, seed: int, topics=(), run_id: str = ""
    ) -> BagTap:
        """A tap recording ``topics`` ((topic, type): every topic of the run) whose bag
        carries what lrmpc-report needs (scenario metrics, controller, seed, the run id);
        add the timing before closing: ``tap.set_run_meta(timing=result.timing)``."""
        return cls(
            path,
            topics,
            **scenario_meta(scenario),
            controller=str(controller),
            seed=int(seed),
            mode="ros",
            run_id=str(run_id),
        )

    def topics(self) -> list[tuple[str, str]]:
        return list(self._topics)

    def add_topic(self, topic: str, msgtype: str, offered_qos: list) -> None:
        """Register ``topic`` with the QoS profiles (rclpy) its publishers offer."""
        self.writer.add_topic(topic, msgtype, [rosbags_qos(q) for q in offered_qos])

    def write(self, topic: str, msgtype: str, data: bytes, t_ns: int) -> None:
        self.writer.write(topic, msgtype, data, t_ns if t_ns else time.time_ns())

    def set_run_meta(self, **values: Any) -> None:
        self.writer.set_run_meta(**values)

    def close(self) -> None:
        self.writer.close()


# ------------------------------------------------------------------------------------
# the command
# ------------------------------------------------------------------------------------
def default_bag_name() -> str:
    return datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def add_arguments(p) -> None:
    p.add_argument("topics", nargs="*", help="topics to record (default: every topic)")
    p.add_argument(
        "--out",
        "-o",
        type=Path,
        default=None,
        help="bag directory to create (default rosbag2_<date>-<time>)",
    )
    p.add_argument("--exclude", default=None, help="regex of topic names not to record")
    p.add_argument(
        "--duration",
        type=float,
        default=0.0,
        help="stop after this many seconds (0: until Ctrl-C / SIGTERM)",
    )
    p.add_argument(
        "--no-run-meta",
        action="store_true",
        help="do not ask plant_sim / lrmpc nodes for the run's parameters",
    )
    p.add_argument("--quiet", action="store_true", help="no status line")


def run(args, out=sys.stderr) -> int:
    path = args.out or Path(default_bag_name())
    if path.exists():
        print(f"lrmpc-monitor record: {path} exists already, not overwriting", file=sys.stderr)
        return 2
    with G.session(args.domain_id, args.discovery) as s:
        writer = BagWriter(path)
        try:
            rec = Recorder(
                s.node, writer, args.topics or None, args.exclude, run_meta=not args.no_run_meta
            )
            print(
                f"lrmpc-monitor record: recording to {path} (domain {s.domain_id}); Ctrl-C to stop",
                file=out,
                flush=True,
            )
            t0 = time.monotonic()
            next_scan = next_status = t0
            while not s.stop.stop:
                now = time.monotonic()
                if args.duration > 0 and now - t0 >= args.duration:
                    break
                if now >= next_scan:
                    rec.scan()
                    next_scan = now + 0.5
                if not args.quiet and now >= next_status and out.isatty():
                    n = sum(writer.counts.values())
                    out.write(f"\r  {len(rec.subs)} topics, {n} messages, {now - t0:.0f} s\x1b[K")
                    out.flush()
                    next_status = now + 1.0
                s.spin_once(0.05)
            # drain what has already arrived (a short grace period, as ros2 bag does)
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                s.spin_once(0.02)
        finally:
            writer.close()
        n = sum(writer.counts.values())
        if out.isatty() and not args.quiet:
            out.write("\n")
        print(
            f"lrmpc-monitor record: {n} messages on {len(writer.counts)} topics written to {path}",
            file=out,
            flush=True,
        )
        for t, c in sorted(writer.counts.items()):
            print(f"  {t}: {c}", file=out)
    return 0
