"""Health reports of a node on ``/diagnostics``: attach in one line, evaluate without ROS.

    from lrmpc_ros.ros_common.diagnostics import attach_health
    self.health = attach_health(self, self.dg, inputs={"measurement": self.sub_meas},
                                counters=lambda: self.counts)

publishes, once a second on the steady (wall) clock, a ``diagnostic_msgs/DiagnosticArray``
on ``/diagnostics`` with one ``DiagnosticStatus`` named ``"<node fqn>: health"`` (the
readiness report of lrmpc_ros.ros_common.node keeps the plain node name, so the two never
overwrite each other):

* level OK / WARN / ERROR, and a message naming every reason: ``stale input: measurement
  (3.2 s)``, ``fallback used (4 in the last 5 s)``, ``deadline missed``, ``solver
  failure``, ``parameter rejected: <reason>``, ``bad message``;
* values: the node's key values (``values()``), its counters, and per input its age
  (``age.<input>`` [s]) and message count (``count.<input>``).

What makes a report WARN or ERROR is decided by :func:`evaluate_health`, a pure function
of plain data (the unit tests call it directly): an input that has arrived before and not
for longer than its ``stale_after_s`` is WARN (ERROR past ``error_after_s`` if set); an
input that never arrived is not stale but "waiting" (a node idle before the run starts is
OK); a counter that increased within the last ``hold_s`` seconds is WARN or ERROR by the
rules in :data:`DEFAULT_RULES` (matched on the counter's name, e.g. ``fallbacks`` ->
"fallback used", ``estimate_timeouts`` -> "deadline missed", ``solver_failures`` -> ERROR);
an error set with :meth:`NodeHealth.set_error` is ERROR until cleared.

Inputs given as subscriptions are timed automatically (the helper wraps the
subscription's callback); inputs given as a number of seconds are timed by calling
:meth:`NodeHealth.input` from the callback. Parameter rejections are seen by wrapping the
on-set callback: ``node.add_on_set_parameters_callback(health.watch_parameters(cb))``.
"""

from __future__ import annotations

import fnmatch
import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

DEFAULT_PERIOD_S = 1.0
DEFAULT_STALE_S = 2.0
DEFAULT_HOLD_S = 5.0


@dataclass(frozen=True)
class Rule:
    """Counters whose name matches ``pattern`` (fnmatch) raise ``level`` with ``reason``."""

    pattern: str
    reason: str
    level: int = WARN


# First match wins. Names of the counters the project's nodes keep (lrmpc: fallbacks,
# estimate_timeouts, late_estimates, stale_measurements, w_outside; gp_estimator: gaps;
# plant: missed.<dg>, late_commands.<dg>, duplicate_commands.<dg>, future_commands.<dg>;
# every node: the refused messages per reason, bad_messages, foreign_messages,
# future_steps, and callback_errors) and the events of NodeHealth.event().
DEFAULT_RULES: tuple[Rule, ...] = (
    Rule("solver_failure*", "solver failure", ERROR),
    Rule("*error*", "error", ERROR),
    Rule("foreign*", "message of another run"),
    Rule("future*", "step far ahead"),
    Rule("w_outside*", "disturbance outside W-hat"),
    Rule("fallback*", "fallback used"),
    Rule("deadline*", "deadline missed"),
    Rule("*timeout*", "deadline missed"),
    Rule("missed*", "deadline missed"),
    Rule("late*", "late input"),
    Rule("duplicate*", "duplicate input"),
    Rule("param*reject*", "parameter rejected"),
    Rule("bad_message*", "bad message"),
    Rule("gap*", "input gap"),
    Rule("stale*", "stale input"),
    Rule("invalid*", "invalid output"),
    Rule("*fail*", "failure"),
)


@dataclass(frozen=True)
class InputState:
    """One input of a node: when it last arrived (steady seconds, None: never)."""

    last_s: float | None = None
    count: int = 0
    stale_after_s: float = DEFAULT_STALE_S
    error_after_s: float | None = None


@dataclass(frozen=True)
class EventState:
    """A counter: its total, when it last increased (steady s) and the last detail text."""

    count: float = 0
    last_s: float | None = None
    detail: str = ""
    recent: float = 0  # increase within the hold window (0: unknown / none)


@dataclass(frozen=True)
class Reason:
    level: int
    text: str
    key: str = ""


@dataclass(frozen=True)
class HealthReport:
    level: int
    message: str
    reasons: tuple[Reason, ...] = ()
    values: dict[str, str] = field(default_factory=dict)

    @property
    def level_name(self) -> str:
        return LEVEL_NAMES.get(self.level, str(self.level))


def format_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isfinite(v) and v == int(v) and abs(v) < 2**53:
            return str(int(v))
        return f"{v:.6g}"
    return str(v)


def rule_for(name: str, rules: Iterable[Rule] = DEFAULT_RULES) -> Rule | None:
    for r in rules:
        if fnmatch.fnmatchcase(name, r.pattern):
            return r
    return None


def evaluate_health(
    now: float,
    inputs: Mapping[str, InputState] | None = None,
    events: Mapping[str, EventState] | None = None,
    values: Mapping[str, Any] | None = None,
    *,
    hold_s: float = DEFAULT_HOLD_S,
    rules: Iterable[Rule] = DEFAULT_RULES,
    active: bool = True,
    error: str | None = None,
) -> HealthReport:
    """The status of a node from plain data (no ROS): level, message, key values.

    ``now`` and every time in ``inputs``/``events`` are on one steady clock [s].
    ``active=False`` (e.g. the run has not started or has finished) suspends the stale
    checks; counters and an explicit ``error`` still count.
    """
    inputs = inputs or {}
    events = events or {}
    rules = tuple(rules)
    reasons: list[Reason] = []
    if error:
        reasons.append(Reason(ERROR, error, "error"))
    waiting = []
    out: dict[str, str] = {}
    for name, st in inputs.items():
        out[f"count.{name}"] = str(st.count)
        if st.last_s is None:
            out[f"age.{name}"] = "never"
            waiting.append(name)
            continue
        age = max(0.0, now - st.last_s)
        out[f"age.{name}"] = f"{age:.3f}"
        if not active:
            continue
        if st.error_after_s is not None and age > st.error_after_s:
            reasons.append(Reason(ERROR, f"stale input: {name} ({age:.1f} s)", name))
        elif age > st.stale_after_s:
            reasons.append(Reason(WARN, f"stale input: {name} ({age:.1f} s)", name))
    for name, ev in events.items():
        out[name] = format_value(ev.count)
        if ev.last_s is None or now - ev.last_s > hold_s:
            continue
        r = rule_for(name, rules)
        if r is None:
            continue
        if ev.detail:
            text = f"{r.reason}: {ev.detail}"
        else:
            inc = f"+{format_value(ev.recent)} in {hold_s:g} s, " if ev.recent > 0 else ""
            text = f"{r.reason} ({name}: {inc}{format_value(ev.count)} in total)"
        reasons.append(Reason(r.level, text, name))
    for k, v in (values or {}).items():
        out[k] = format_value(v)
    level = max((r.level for r in reasons), default=OK)
    if reasons:
        message = "; ".join(r.text for r in sorted(reasons, key=lambda r: -r.level))
    elif waiting and active:
        message = "waiting for " + ", ".join(waiting)
    else:
        message = "ok" if active else "idle"
    return HealthReport(level, message, tuple(reasons), out)


class CounterTracker:
    """Turns polled cumulative counters into :class:`EventState` (when each last grew and
    by how much within the last ``hold_s``)."""

    def __init__(self, hold_s: float = DEFAULT_HOLD_S) -> None:
        self.hold_s = float(hold_s)
        self._state: dict[str, EventState] = {}
        self._hist: dict[str, list[tuple[float, float]]] = {}

    def update(
        self, now: float, counters: Mapping[str, Any], details: Mapping[str, str] | None = None
    ) -> dict[str, EventState]:
        details = details or {}
        for name, raw in counters.items():
            try:
                c = float(raw)
            except (TypeError, ValueError):
                continue
            old = self._state.get(name)
            hist = self._hist.setdefault(name, [])
            if old is None:
                # the first look: a non-zero count is news (the node counted before)
                last = now if c > 0 else None
                hist.append((now, 0.0))
            elif c > old.count:
                last = now
            elif c < old.count:  # reset (node restarted): not an event
                last = old.last_s
                hist.clear()
                hist.append((now, c))
            else:
                last = old.last_s
            hist.append((now, c))
            while len(hist) > 2 and hist[1][0] <= now - self.hold_s:
                hist.pop(0)
            recent = c - hist[0][1] if last is not None and now - last <= self.hold_s else 0.0
            self._state[name] = EventState(
                c, last, details.get(name, old.detail if old else ""), max(0.0, recent)
            )
        return dict(self._state)


# ------------------------------------------------------------------------------------
# the ROS side
# ------------------------------------------------------------------------------------
class NodeHealth:
    """Publishes one node's health on /diagnostics; see the module docstring."""

    def __init__(
        self,
        node,
        hardware_id: str = "",
        inputs: Mapping[str, Any] | None = None,
        counters: Callable[[], Mapping[str, Any]] | None = None,
        values: Callable[[], Mapping[str, Any]] | None = None,
        active: Callable[[], bool] | None = None,
        period_s: float = DEFAULT_PERIOD_S,
        stale_after_s: float = DEFAULT_STALE_S,
        error_after_s: float | None = None,
        hold_s: float = DEFAULT_HOLD_S,
        rules: Iterable[Rule] = DEFAULT_RULES,
        name: str | None = None,
        topic: str = "/diagnostics",
    ):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        from lrmpc_ros.ros_common import qos

        self.node = node
        self.hardware_id = hardware_id
        self.name = name or f"{node.get_fully_qualified_name()}: health"
        self.counters = counters or (lambda: {})
        self.values = values or (lambda: {})
        self.active = active or (lambda: True)
        self.hold_s = float(hold_s)
        self.rules = tuple(rules)
        self._stale = float(stale_after_s)
        self._error_after = error_after_s
        self._inputs: dict[str, list] = {}  # name -> [last_s, count, stale_s, error_s]
        self._events: dict[str, float] = {}
        self._details: dict[str, str] = {}
        self._error: str | None = None
        self._tracker = CounterTracker(hold_s)
        self.last_report: HealthReport | None = None
        for key, spec in (inputs or {}).items():
            self.add_input(key, spec)
        self._pub = node.create_publisher(DiagnosticArray, topic, qos.DIAGNOSTICS)
        self._timer = node.create_timer(
            float(period_s), self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    # ---- what the node reports --------------------------------------------------------
    def add_input(self, name: str, spec: Any = None) -> None:
        """``spec``: a Subscription (timed automatically), seconds, or (subscription, s)."""
        sub, stale = None, self._stale
        if isinstance(spec, tuple):
            sub, stale = spec
        elif isinstance(spec, (int, float)):
            stale = float(spec)
        elif spec is not None:
            sub = spec
        self._inputs[name] = [None, 0, float(stale), self._error_after]
        if sub is not None:
            self._wrap(sub, name)

    def _wrap(self, sub, name: str) -> None:
        cb = sub.callback
        mark = self.input

        if _takes_two(cb):

            def timed(msg, info, _cb=cb):
                mark(name)
                return _cb(msg, info)
        else:

            def timed(msg, _cb=cb):
                mark(name)
                return _cb(msg)

        sub.callback = timed

    def input(self, name: str, now: float | None = None) -> None:
        """An input arrived (call from the callback, if not given as a subscription)."""
        st = self._inputs.get(name)
        if st is None:
            st = self._inputs[name] = [None, 0, self._stale, self._error_after]
        st[0] = time.monotonic() if now is None else now
        st[1] += 1

    def event(self, kind: str, detail: str = "") -> None:
        """Count an event: ``fallback``, ``deadline_missed``, ``solver_failure``,
        ``parameter_rejected``, ``bad_message`` or any name the rules know."""
        self._events[kind] = self._events.get(kind, 0) + 1
        if detail:
            self._details[kind] = detail

    def set_error(self, text: str | None) -> None:
        """An ERROR that holds until cleared with ``set_error(None)``."""
        self._error = text

    def watch_parameters(self, callback):
        """Wrap an on-set-parameters callback: rejections become ``parameter_rejected``."""

        def watched(params):
            result = callback(params)
            if not getattr(result, "successful", True):
                self.event("parameter_rejected", getattr(result, "reason", "") or "rejected")
            return result

        return watched

    def watch_node_parameters(self) -> None:
        """Count every rejected parameter change of the node, including those rclpy itself
        rejects (read-only, out of the descriptor's range) before any on-set callback runs:
        a change seen by the pre-set hook but not by the post-set hook (which rclpy calls
        only on success) was rejected. ``set_parameters`` is synchronous, so the check at
        the next report is exact."""
        self._param_pending: list[str] = []

        def pre(params):
            self._param_pending.extend(p.name for p in params)
            return params

        def post(params):
            done = {p.name for p in params}
            self._param_pending = [n for n in self._param_pending if n not in done]

        self.node.add_pre_set_parameters_callback(pre)
        self.node.add_post_set_parameters_callback(post)

    def _collect_rejected_parameters(self) -> None:
        pending = getattr(self, "_param_pending", None)
        if pending:
            self.event("parameter_rejected", ", ".join(sorted(set(pending))))
            pending.clear()

    # ---- the report -------------------------------------------------------------------
    def evaluate(self, now: float | None = None) -> HealthReport:
        now = time.monotonic() if now is None else now
        counts = dict(self.counters())
        counts.update(self._events)
        events = self._tracker.update(now, counts, self._details)
        inputs = {k: InputState(v[0], v[1], v[2], v[3]) for k, v in self._inputs.items()}
        try:
            values = dict(self.values())
        except Exception as exc:  # noqa: BLE001 - a broken value must not stop the report
            values = {"values_error": repr(exc)}
        return evaluate_health(
            now,
            inputs,
            events,
            values,
            hold_s=self.hold_s,
            rules=self.rules,
            active=bool(self.active()),
            error=self._error,
        )

    def publish(self) -> HealthReport:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        self._collect_rejected_parameters()
        rep = self.evaluate()
        self.last_report = rep
        st = DiagnosticStatus(
            level=bytes([rep.level]),
            name=self.name,
            message=rep.message,
            hardware_id=self.hardware_id,
        )
        st.values = [KeyValue(key=k, value=v) for k, v in rep.values.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(msg)
        return rep


def _takes_two(cb) -> bool:
    import inspect

    try:
        inspect.signature(cb).bind(object())
        return False
    except TypeError:
        return True


def attach_health(node, hardware_id: str = "", **kwargs) -> NodeHealth:
    """The one line a node adds; see :class:`NodeHealth` for the keyword arguments."""
    return NodeHealth(node, hardware_id, **kwargs)
