"""What every node of the project shares around its own callbacks (rclpy).

* :func:`run_node`: the ``main()`` of a node: init, build, spin, exit code (2 and one line
  naming the parameter for a bad one); :func:`run_nodes`, the same for several nodes in
  one process and one executor (``lrmpc-launch --compose``); with :func:`ros_session`,
  :func:`make_executor`, :func:`spin` and :class:`StopFlag` (SIGINT/SIGTERM end the spin
  between callbacks);
* :func:`attach_reports`: the set-up call after a node's publishers and subscriptions:
  the readiness report (:class:`Readiness`), the health report
  (:mod:`lrmpc_ros.ros_common.diagnostics`) and the run-time parameter checks;
* what no input can break: :func:`guarded` (no exception escapes a callback: it is
  counted in ``callback_errors`` and logged), :func:`count_rejected` (a rejected message
  counted per reason: ``bad_messages``, ``foreign_messages``, ...), :func:`guard_clock`
  (a /clock message rclpy cannot convert is dropped, not fatal), :class:`MeasurementInput`
  (the measurement input of the nodes that answer every step);
* :func:`namespace_dg` (the DG a per-DG node serves), :func:`steady_clock`.

Readiness: every node reports on /diagnostics (diagnostic_msgs/DiagnosticArray, one
DiagnosticStatus named after the node) whether each of its required subscriptions has a
*matched* publisher, i.e. whether this node's DDS participant has matched the writer. The
orchestrator starts the plant only when every node says ``ready``: the matching is
confirmed from both ends of every link, not inferred from the graph seen by a third
participant. The report is published on a steady (wall) clock, so it also runs while the
simulated clock stands still.
"""

from __future__ import annotations

import contextlib
import functools
import math
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException

from lrmpc_ros.common.bounds import AHEAD, FUTURE, STALE, SignalBounds, StepWindow
from lrmpc_ros.common.inbound import BAD, Rejected
from lrmpc_ros.common.signals import Measurement
from lrmpc_ros.ros_common import qos
from lrmpc_ros.ros_common.diagnostics import NodeHealth, attach_health
from lrmpc_ros.ros_common.params import ParameterError, ParamSpec, on_set_callback
from lrmpc_ros.ros_common.wire import JointStateReader, decode_measurement

EXIT_OK = 0
EXIT_BAD_PARAMETER = 2
EXIT_ERROR = 1

STEADY = ClockType.STEADY_TIME


def make_executor(context=None):
    """EventsExecutor where available (measured faster here), else SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)


class StopFlag:
    """SIGINT/SIGTERM set a flag; the spin loop ends between two callbacks.

    rclpy's own handlers shut the context down at once, and a callback that is running
    then fails on its next publish ("publisher's context is invalid"); this way every
    callback finishes and the node shuts down cleanly.
    """

    def __init__(self) -> None:
        self.stop = False
        self.signum: int | None = None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, _frame) -> None:
        if self.stop:  # a second signal: stop now
            raise KeyboardInterrupt
        self.stop, self.signum = True, signum


def spin(executor, context, stop: StopFlag | None = None, period_s: float = 0.1) -> None:
    """Spin until the context shuts down (or ``stop`` is set).

    A loop of ``spin_once``: with the rclpy 7.1 wheels used here, ``EventsExecutor.spin()``
    never fires timers and ignores shutdown (measured), while ``spin_once`` works and is
    what gave the 0.17 ms round trip between two processes. ``context.ok()`` takes a lock
    (~0.9 us) and the loop turns several times a step, so it is asked once per
    ``period_s`` of wall time; ``stop`` is read on every turn.
    """
    next_check = 0.0
    while not (stop and stop.stop):
        now = time.monotonic()
        if now >= next_check:
            if not context.ok():
                return
            next_check = now + period_s
        executor.spin_once(timeout_sec=period_s)


@contextlib.contextmanager
def ros_session(args=None, context=None, domain_id=None, signal_handler_options=None):
    """``with rclpy.init(args=args):`` on rclpy versions where init is a context manager.

    Jazzy's ``rclpy.init`` (7.1) returns None, so this does the same by hand: init, and
    ``try_shutdown`` on the way out.
    """
    ret = rclpy.init(
        args=args,
        context=context,
        domain_id=domain_id,
        signal_handler_options=signal_handler_options,
    )
    if hasattr(ret, "__enter__"):
        with ret:
            yield
        return
    try:
        yield
    finally:
        ctx = context or rclpy.get_default_context()
        ctx.try_shutdown()


def steady_clock() -> Clock:
    """A steady (wall) clock for timers that must run while simulated time stands still."""
    return Clock(clock_type=STEADY)


def run_node(factory: Callable[[], object], args=None, name: str = "node") -> int:
    """main() of a node: init, build, spin an EventsExecutor, exit code (:func:`run_nodes`
    with one node)."""
    return run_nodes([(name, factory)], args=args)


def run_nodes(factories: Iterable[tuple[str, Callable[[], object]]], args=None) -> int:
    """main() of a process of one or more nodes: init, build each ``(name, factory)`` in
    order, spin them all in one EventsExecutor, exit code.

    A bad parameter at start-up (ParameterError, or the core's ValueError naming a
    setting) logs one clear line naming the node and returns 2 (the nodes built so far
    are destroyed); Ctrl-C and an external shutdown are a normal end.
    """
    from rclpy.signals import SignalHandlerOptions

    nodes: list = []
    stop = StopFlag()
    stop.install()
    try:
        with ros_session(args=args, signal_handler_options=SignalHandlerOptions.NO):
            executor = make_executor()
            try:
                for name, factory in factories:
                    try:
                        nodes.append(factory())
                    except (ParameterError, ValueError) as exc:
                        print(f"[{name}] invalid parameter: {exc}", file=sys.stderr, flush=True)
                        return EXIT_BAD_PARAMETER
                    executor.add_node(nodes[-1])
                spin(executor, rclpy.get_default_context(), stop)
            finally:
                executor.shutdown()
                for node in nodes:
                    node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return EXIT_OK


class Readiness:
    """Publishes the node's readiness and counters on /diagnostics (steady clock)."""

    def __init__(
        self,
        node,
        hardware_id: str,
        required: Iterable = (),
        period_s: float = 0.1,
        counters: Callable[[], dict] | None = None,
        extra_ready: Callable[[], tuple[bool, str]] | None = None,
        run_id: str = "",
    ):
        self.node = node
        self.hardware_id = hardware_id
        self.run_id = run_id
        self.required = list(required)  # subscriptions that need >= 1 matched publisher
        self.counters = counters or (lambda: {})
        self.name = node.get_fully_qualified_name()
        # once every publisher matched: (ready, message) of the node's own condition
        self.extra_ready = extra_ready or (lambda: (True, ""))
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self._timer = node.create_timer(period_s, self.publish, clock=steady_clock())
        self._slow = False

    def status(self) -> tuple[bool, str]:
        waiting = [s.topic_name for s in self.required if s.get_publisher_count() < 1]
        if waiting:
            return False, "waiting for publishers on " + ", ".join(waiting)
        return self.extra_ready()

    def publish(self) -> None:
        ready, message = self.status()
        st = DiagnosticStatus(
            level=DiagnosticStatus.OK if ready else DiagnosticStatus.WARN,
            name=self.name,
            message=message or ("ready" if ready else "not ready"),
            hardware_id=self.hardware_id,
        )
        values = {"ready": "true" if ready else "false", "run_id": self.run_id}
        values.update({k: str(v) for k, v in self.counters().items()})
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(msg)
        if ready and not self._slow:  # once ready, a 1 Hz heartbeat is enough
            self._slow = True
            self._timer.cancel()
            self.node.destroy_timer(self._timer)
            self._timer = self.node.create_timer(1.0, self.publish, clock=steady_clock())


def namespace_dg(node) -> str:
    """The DG a per-DG node serves: its namespace (``/dg1`` -> ``dg1``; ``dg1`` if none)."""
    return node.get_namespace().strip("/") or "dg1"


@dataclass(frozen=True)
class NodeReports:
    """What :func:`attach_reports` set up: the readiness and the health report."""

    readiness: Readiness
    health: NodeHealth


def attach_reports(
    node,
    hardware_id: str,
    specs: Iterable[ParamSpec],
    *,
    inputs: Mapping[str, Any],
    counters: Callable[[], Mapping[str, Any]],
    required: Iterable | None = None,
    apply: Callable[[str, Any], None] | None = None,
    fixed: Iterable[str] = (),
    values: Callable[[], Mapping[str, Any]] | None = None,
    active: Callable[[], bool] | None = None,
    extra_ready: Callable[[], tuple[bool, str]] | None = None,
    run_id: str = "",
) -> NodeReports:
    """What every node of the project reports and checks, set up in one call once its
    publishers and subscriptions exist:

    * readiness on /diagnostics: ready when every subscription of ``required`` (default:
      those of ``inputs``) has a matched publisher and ``extra_ready()`` (if given) says
      so, with the node's ``counters``;
    * health on /diagnostics: ``inputs`` (name -> subscription) timed, ``counters`` and
      ``values`` reported, see :mod:`lrmpc_ros.ros_common.diagnostics`;
    * parameter changes at run time checked against ``specs``: accepted values passed to
      ``apply(name, value)``, read-only ones and the core settings ``fixed`` refused, and
      every rejection (rclpy's own too) shown in the health report.

    Both reports carry the node's ``run_id`` (the orchestrator takes only its own run's).
    """
    subs = list(inputs.values()) if required is None else list(required)
    readiness = Readiness(
        node, hardware_id, subs, counters=counters, extra_ready=extra_ready, run_id=run_id
    )
    own_values = values or (lambda: {})
    health = attach_health(
        node,
        hardware_id,
        inputs=inputs,
        counters=counters,
        values=lambda: {"run_id": run_id, **own_values()},
        active=active,
    )
    node.add_on_set_parameters_callback(on_set_callback(specs, apply, fixed))
    health.watch_node_parameters()
    return NodeReports(readiness, health)


def log_limited(node, key: str, text: str, level: str = "warn", period_s: float = 1.0) -> None:
    """Log ``text`` unless a line of the same ``key`` was logged less than ``period_s``
    ago. rclpy's own ``throttle_duration_sec`` costs ~0.9 ms a call here (it inspects the
    caller's frame), too much on a path that refuses thousands of messages a second."""
    last = node.__dict__.setdefault("_log_last", {})
    now = time.monotonic()
    if now - last.get(key, -math.inf) >= period_s:
        last[key] = now
        getattr(node.get_logger(), level)(text)


def guarded(node, callback: Callable, what: str) -> Callable:
    """``callback`` (of a subscription or timer of ``node``) that never raises: an
    exception is counted in ``node.counts["callback_errors"]`` and logged (once a second
    at most, with its traceback); the node keeps running."""

    @functools.wraps(callback)
    def safe(*args):
        try:
            return callback(*args)
        except Exception as exc:  # noqa: BLE001 - nothing may escape into the executor
            node.counts["callback_errors"] = node.counts.get("callback_errors", 0) + 1
            text = f"{what}: {type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}"
            log_limited(node, f"error {what}", text, "error")

    return safe


def count_rejected(node, what: str, exc: Exception) -> None:
    """A message of input ``what`` refused: counted under its reason (Rejected.counter,
    else ``bad_messages``) in ``node.counts`` and logged, once a second at most."""
    counter = exc.counter if isinstance(exc, Rejected) else BAD
    node.counts[counter] = node.counts.get(counter, 0) + 1
    log_limited(node, f"{what} {counter}", f"{what} refused ({counter}): {exc}")


def guard_clock(node) -> None:
    """rclpy's own /clock subscription (use_sim_time) converts every message with
    ``Time.from_msg``, which raises on a negative time: wrap it so that such a message is
    dropped and counted in ``bad_messages`` instead of ending the node."""
    source = getattr(node, "_time_source", None)
    sub = getattr(source, "_clock_sub", None)
    if sub is None:
        return
    convert = sub.callback

    def checked(msg):
        try:
            convert(msg)
        except (ValueError, OverflowError) as exc:
            count_rejected(node, "/clock", exc)

    sub.callback = checked


class MeasurementInput:
    """The /<dg>/measurement input of a node that answers every step (gp_estimator, droop):
    decoded and checked (:func:`lrmpc_ros.common.inbound.measurement`, the run's
    ``frame`` expected, None: any), then its step against the one the node expects
    (:class:`StepWindow`)."""

    def __init__(self, node, bounds: SignalBounds, frame: str | None):
        self.node = node
        self.bounds = bounds
        self.frame = frame
        self.window = StepWindow(bounds.step_window)
        self.reader = JointStateReader()
        for key in (BAD, "foreign_messages", "stale_measurements", "future_steps", "gaps"):
            node.counts.setdefault(key, 0)

    def accept(self, data: bytes, next_k: int) -> Measurement | None:
        """The Measurement of the message's CDR bytes ``data`` (a raw subscription), or None
        for a refused message (counted): malformed or foreign,
        older than ``next_k`` (``stale_measurements``) or too far ahead (``future_steps``).
        A step a little ahead is accepted, counted in ``gaps`` and logged."""
        try:
            m = decode_measurement(self.reader.read(data), self.bounds, self.frame)
        except ValueError as exc:
            count_rejected(self.node, "measurement", exc)
            return None
        verdict = self.window.classify(m.k, next_k)
        counts = self.node.counts
        if verdict == STALE:
            counts["stale_measurements"] += 1
            return None
        if verdict == FUTURE:
            count_rejected(
                self.node,
                "measurement",
                Rejected("future_steps", f"step {m.k}, expected {next_k}"),
            )
            return None
        if verdict == AHEAD:
            counts["gaps"] += 1
            self.node.get_logger().warn(f"measurement gap: expected step {next_k}, got {m.k}")
        return m
