"""``lrmpc-monitor hz TOPIC``: message rate in wall time and in simulated time.

Wall rate: from the arrival times. Sim rate: from the message stamps (``header.stamp``,
or the ``clock`` of rosgraph_msgs/Clock), which here are simulated time: a lockstep run
publishes 4000 measurements per simulated second whatever its wall speed. Both over a
sliding window of the last ``--window`` messages, with mean, min, max and standard
deviation of the period (like ``ros2 topic hz``, which reports the wall side only).

The subscription is raw (serialized CDR): the stamp is read from the first 8 bytes of the
payload, so rates of kHz topics are measured without deserializing them.
"""

from __future__ import annotations

import math
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from lrmpc_ros.apps.monitor import graph as G

STAMP_FIELD_TYPES = ("std_msgs/Header", "builtin_interfaces/Time")


@dataclass(frozen=True)
class PeriodStats:
    rate_hz: float
    mean_s: float
    min_s: float
    max_s: float
    std_s: float
    n: int  # number of periods


def period_stats(times: np.ndarray) -> PeriodStats | None:
    """Statistics of the differences of increasing ``times`` (None with < 2 samples)."""
    t = np.asarray(times, dtype=float)
    if t.size < 2:
        return None
    d = np.diff(t)
    mean = float(np.mean(d))
    rate = 1.0 / mean if mean > 0 else math.inf
    return PeriodStats(rate, mean, float(np.min(d)), float(np.max(d)), float(np.std(d)), d.size)


class RateWindow:
    """The last ``window`` arrivals (wall seconds) and stamps (sim seconds or None)."""

    def __init__(self, window: int = 1000):
        self.window = max(2, int(window))
        self.wall: deque[float] = deque(maxlen=self.window)
        self.sim: deque[float] = deque(maxlen=self.window)
        self.total = 0
        self.out_of_order = 0

    def add(self, wall_s: float, stamp_s: float | None = None) -> None:
        self.total += 1
        self.wall.append(wall_s)
        if stamp_s is not None:
            if self.sim and stamp_s < self.sim[-1]:
                # time went back (a new run, a replayed history): start the window again
                self.out_of_order += 1
                self.sim.clear()
                self.wall.clear()
                self.wall.append(wall_s)
            self.sim.append(stamp_s)

    def stats(self) -> tuple[PeriodStats | None, PeriodStats | None]:
        return period_stats(np.fromiter(self.wall, float)), period_stats(
            np.fromiter(self.sim, float)
        )


def _fmt_period(s: float) -> str:
    a = abs(s)
    if a >= 1.0:
        return f"{s:.3f} s"
    if a >= 1e-3:
        return f"{s * 1e3:.3f} ms"
    return f"{s * 1e6:.1f} us"


def format_stats(wall: PeriodStats | None, sim: PeriodStats | None, total: int) -> str:
    if wall is None:
        return f"waiting ({total} message{'s' if total != 1 else ''})"
    parts = []
    if sim is not None:
        parts.append(
            f"sim {sim.rate_hz:.3f} Hz (period {_fmt_period(sim.mean_s)}, "
            f"min {_fmt_period(sim.min_s)}, max {_fmt_period(sim.max_s)}, "
            f"std {_fmt_period(sim.std_s)})"
        )
    parts.append(
        f"wall {wall.rate_hz:.3f} Hz (period {_fmt_period(wall.mean_s)}, "
        f"min {_fmt_period(wall.min_s)}, max {_fmt_period(wall.max_s)}, "
        f"std {_fmt_period(wall.std_s)})"
    )
    return " | ".join(parts) + f"  window {wall.n + 1}, total {total}"


def stamp_reader(cls):
    """A function CDR bytes -> stamp seconds, or None if the type carries no stamp first."""
    get = getattr(cls, "get_fields_and_field_types", None)
    if get is None:
        return None
    ftypes = list(get().values())
    if not ftypes or ftypes[0] not in STAMP_FIELD_TYPES:
        return None
    le, be = struct.Struct("<iI"), struct.Struct(">iI")

    def read(data: bytes) -> float | None:
        if len(data) < 12:
            return None
        sec, nsec = (le if data[1] & 1 else be).unpack_from(data, 4)
        return sec + nsec * 1e-9

    return read


def add_arguments(p) -> None:
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=1000, help="messages in the sliding window")
    p.add_argument("--period", type=float, default=1.0, help="seconds between reports")
    p.add_argument(
        "--duration", type=float, default=0.0, help="stop after this many seconds (0: until Ctrl-C)"
    )
    p.add_argument("--type", default=None, help="message type if the topic is not up yet")
    p.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the topic to appear (0: forever)",
    )


def measure(
    sess,
    topic: str,
    cls,
    window: int = 1000,
    duration: float = 0.0,
    period: float = 1.0,
    report=None,
) -> RateWindow:
    """Subscribe (volatile: no replayed history) and collect arrivals until done."""
    rw = RateWindow(window)
    read = stamp_reader(cls)
    mono = time.monotonic

    def on_raw(data: bytes) -> None:
        rw.add(mono(), read(data) if read is not None else None)

    qos = G.adapted_qos(sess.node, topic, depth=max(10, min(window, 1000)), durability="volatile")
    sub = sess.node.create_subscription(cls, topic, on_raw, qos, raw=True)
    t0 = mono()
    next_report = t0 + period
    try:
        while not sess.stop.stop:
            now = mono()
            if duration > 0 and now - t0 >= duration:
                break
            sess.spin_once(min(0.05, max(0.0, next_report - now)))
            if report is not None and mono() >= next_report:
                report(rw)
                next_report += period
    finally:
        sess.node.destroy_subscription(sub)
    return rw


def run(args, out=sys.stdout) -> int:
    topic = G.resolve_topic(args.topic)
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
                    f"lrmpc-monitor hz: no publisher of {topic} on domain {s.domain_id}",
                    file=sys.stderr,
                )
                return 1
            type_name = types[0]
        cls = G.import_message(type_name)

        def report(rw: RateWindow) -> None:
            w, sm = rw.stats()
            print(f"{topic}: {format_stats(w, sm, rw.total)}", file=out, flush=True)

        rw = measure(s, topic, cls, args.window, args.duration, args.period, report)
        if args.duration > 0:
            report(rw)
    return 0
