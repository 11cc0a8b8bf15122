"""The monitor's DDS session and what it sees of the ROS graph (topics, nodes, types, QoS).

Everything here uses plain rclpy graph queries, so it shows what ``ros2 topic list -v``
and ``ros2 node list`` show, for every node on the domain (ours or not). The monitor's
own node is hidden (its name starts with ``_``, the ROS convention) and its endpoints are
left out of the counts.
"""

from __future__ import annotations

import importlib
import os
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

DEFAULT_DOMAIN_ID = 42  # the one lrmpc-launch and `make demo` use when ROS_DOMAIN_ID is unset


def default_domain_id() -> int:
    try:
        return int(os.environ.get("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID))
    except ValueError:
        return DEFAULT_DOMAIN_ID


def add_connection_arguments(p) -> None:
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help=f"ROS domain (default: $ROS_DOMAIN_ID, else {DEFAULT_DOMAIN_ID} as lrmpc-launch)",
    )
    p.add_argument(
        "--discovery",
        choices=("localhost", "subnet"),
        default=None,
        help="DDS discovery range (default: $ROS_AUTOMATIC_DISCOVERY_RANGE, else "
        "localhost: nothing leaves this host)",
    )


# ------------------------------------------------------------------------------------
# session
# ------------------------------------------------------------------------------------
class StopFlag:
    """SIGINT/SIGTERM set ``stop``; a second one raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.stop = False
        self.signum: int | None = None
        self._old: dict = {}

    def install(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests): no handlers
                pass
        return self

    def restore(self) -> None:
        for sig, h in self._old.items():
            signal.signal(sig, h)
        self._old.clear()

    def _handler(self, signum, _frame) -> None:
        if self.stop:
            raise KeyboardInterrupt
        self.stop, self.signum = True, signum


def make_executor(context):
    """EventsExecutor where available (it keeps up with kHz topics), else single-threaded."""
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)


@dataclass
class Session:
    context: object
    node: object
    executor: object
    stop: StopFlag
    domain_id: int

    def spin_for(self, seconds: float, step: float = 0.05) -> None:
        end = time.monotonic() + seconds
        while not self.stop.stop:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(step, left))

    def spin_once(self, timeout: float = 0.05) -> None:
        self.executor.spin_once(timeout_sec=timeout)


@contextmanager
def session(
    domain_id: int | None = None,
    discovery: str | None = None,
    name: str = "_lrmpc_monitor",
    context=None,
    handle_signals: bool = True,
) -> Iterator[Session]:
    """An rclpy context on ``domain_id`` with one hidden node; shut down on exit.

    ``context``: an initialised rclpy Context to use (tests); then it is not shut down.
    The discovery range is set in the environment before init (rmw reads it there).
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    if discovery is not None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery.upper()
    elif not os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    dom = default_domain_id() if domain_id is None else int(domain_id)
    own = context is None
    stop = StopFlag()
    if handle_signals:
        stop.install()
    ctx = context
    node = executor = None
    try:
        if own:
            ctx = Context()
            rclpy.init(context=ctx, domain_id=dom, signal_handler_options=SignalHandlerOptions.NO)
        node = Node(
            f"{name}_{os.getpid()}_{id(stop) % 10000}",
            context=ctx,
            enable_rosout=False,
            start_parameter_services=False,
        )
        executor = make_executor(ctx)
        executor.add_node(node)
        yield Session(ctx, node, executor, stop, dom)
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if own and ctx is not None:
            ctx.try_shutdown()
        stop.restore()


# ------------------------------------------------------------------------------------
# graph queries
# ------------------------------------------------------------------------------------
@dataclass
class TopicInfo:
    name: str
    types: list[str]
    publishers: int
    subscribers: int
    publisher_nodes: list[str] = field(default_factory=list)
    subscriber_nodes: list[str] = field(default_factory=list)


@dataclass
class NodeInfo:
    name: str  # fully qualified
    publishers: list[tuple[str, list[str]]]
    subscribers: list[tuple[str, list[str]]]
    services: int


def _fqn(ns: str, name: str) -> str:
    return ns.rstrip("/") + "/" + name


def is_hidden(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("/") if part)


def _own(node) -> tuple[str, str]:
    return node.get_name(), node.get_namespace()


def _endpoints(infos, own) -> list[str]:
    return sorted(
        _fqn(i.node_namespace, i.node_name) for i in infos if (i.node_name, i.node_namespace) != own
    )


def topics(node, include_hidden: bool = False) -> list[TopicInfo]:
    """Every topic on the domain with its types and endpoint counts (ours left out)."""
    own = _own(node)
    out = []
    for name, types in sorted(node.get_topic_names_and_types()):
        pubs = _endpoints(node.get_publishers_info_by_topic(name), own)
        subs = _endpoints(node.get_subscriptions_info_by_topic(name), own)
        if not pubs and not subs:
            continue  # only our own endpoints
        if not include_hidden and is_hidden(name):
            continue
        out.append(TopicInfo(name, list(types), len(pubs), len(subs), pubs, subs))
    return out


def nodes(node, include_hidden: bool = False) -> list[NodeInfo]:
    own = _own(node)
    out = []
    seen = set()
    for name, ns in node.get_node_names_and_namespaces():
        if (name, ns) == own or (name, ns) in seen:
            continue
        seen.add((name, ns))
        fqn = _fqn(ns, name)
        if not include_hidden and is_hidden(fqn):
            continue
        try:
            pubs = node.get_publisher_names_and_types_by_node(name, ns)
            subs = node.get_subscriber_names_and_types_by_node(name, ns)
            srvs = node.get_service_names_and_types_by_node(name, ns)
        except Exception:  # noqa: BLE001 - the node left between the two queries
            continue
        out.append(
            NodeInfo(
                fqn,
                sorted((t, list(ty)) for t, ty in pubs),
                sorted((t, list(ty)) for t, ty in subs),
                len(srvs),
            )
        )
    return sorted(out, key=lambda n: n.name)


def wait_for_graph(
    sess: Session,
    timeout_s: float = 5.0,
    settle_s: float = 1.0,
    want_topic: str | None = None,
    min_s: float = 2.0,
) -> None:
    """Spin until discovery has had its say; at most ``timeout_s``.

    Discovery is asynchronous and, with Fast DDS on loopback, a participant is sometimes
    only found at the other side's next announcement (every 3 s; measured here), so a
    one-shot listing waits at least ``min_s``, then until the graph (nodes, topics and
    endpoint counts) has not changed for ``settle_s`` and holds some other node, or the
    timeout. With ``want_topic``: until that topic has a publisher (or the timeout).
    """
    start = time.monotonic()
    end = start + max(timeout_s, min_s)
    last_sig, since = None, start
    node = sess.node
    own = (node.get_name(), node.get_namespace())
    while time.monotonic() < end and not sess.stop.stop:
        sess.spin_once(0.05)
        if want_topic is not None:
            if node.count_publishers(want_topic) > 0 and topic_types(node, want_topic):
                return
            continue
        names = sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types())
        others = sorted(n for n in node.get_node_names_and_namespaces() if n != own)
        # endpoints arrive after the participants: count them too
        sig = (
            tuple(names),
            tuple(others),
            tuple((node.count_publishers(n), node.count_subscribers(n)) for n, _ in names),
        )
        now = time.monotonic()
        if sig != last_sig:
            last_sig, since = sig, now
        elif others and now - since >= settle_s and now - start >= min_s:
            return


def topic_types(node, topic: str) -> list[str]:
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


def import_message(type_name: str):
    """``'sensor_msgs/msg/JointState'`` (or ``sensor_msgs/JointState``) -> the class."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f"not a message type: {type_name!r}")
    pkg, sub, cls = parts
    try:
        mod = importlib.import_module(f"{pkg}.{sub}")
        return getattr(mod, cls)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"message type {type_name} is not installed here ({exc})") from None


def resolve_topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


# ------------------------------------------------------------------------------------
# QoS chosen from the publishers (as ros2 topic echo / ros2 bag record do)
# ------------------------------------------------------------------------------------
def adapted_qos(node, topic: str, depth: int = 10, durability: str = "auto"):
    """A profile that matches every publisher of ``topic``.

    Reliable if all publishers are reliable (else best effort); transient-local if all are
    (``durability='auto'``; ``'volatile'`` forces volatile, e.g. for rate measurements that
    must not count a replayed history).
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    infos = node.get_publishers_info_by_topic(topic)
    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.VOLATILE
    if infos:
        if any(i.qos_profile.reliability != ReliabilityPolicy.RELIABLE for i in infos):
            rel = ReliabilityPolicy.BEST_EFFORT
        if durability == "auto" and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        ):
            dur = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)


def format_topics(rows: list[TopicInfo], verbose: bool = False) -> str:
    if not rows:
        return "(no topics)"
    w = max(len(r.name) for r in rows)
    wt = max(len(", ".join(r.types)) for r in rows)
    lines = [f"{'TOPIC':<{w}}  {'TYPE':<{wt}}  PUB  SUB"]
    for r in rows:
        lines.append(
            f"{r.name:<{w}}  {', '.join(r.types):<{wt}}  {r.publishers:>3}  {r.subscribers:>3}"
        )
        if verbose:
            for n in r.publisher_nodes:
                lines.append(f"{'':<{w}}    pub: {n}")
            for n in r.subscriber_nodes:
                lines.append(f"{'':<{w}}    sub: {n}")
    return "\n".join(lines)


def format_nodes(rows: list[NodeInfo], verbose: bool = False) -> str:
    if not rows:
        return "(no nodes)"
    w = max(len(r.name) for r in rows)
    lines = [f"{'NODE':<{w}}  PUB  SUB  SRV"]
    for r in rows:
        lines.append(
            f"{r.name:<{w}}  {len(r.publishers):>3}  {len(r.subscribers):>3}  {r.services:>3}"
        )
        if verbose:
            for t, ty in r.publishers:
                lines.append(f"    pub {t} [{', '.join(ty)}]")
            for t, ty in r.subscribers:
                lines.append(f"    sub {t} [{', '.join(ty)}]")
    return "\n".join(lines)
