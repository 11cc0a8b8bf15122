"""``lrmpc-monitor dashboard``: a live terminal view of a running microgrid.

Per DG: v_d, v_q against their references, a running voltage THD over the last whole
cycles, P, Q (mean over the last cycle) and the frequency (if a reference carries
omega), the GP mean and band width, the controller's status, step time (median / p99),
fallbacks and missed steps, the tube margins; and every /diagnostics status.

Three layers, the first two ROS-free and unit-tested:

* :class:`DashboardState` and its ``on_*`` methods ingest decoded messages (channel names
  and values, as in lrmpc_ros.ros_common.wire);
* :func:`render` turns a state into the text of one frame (a pure function: a test
  renders a frame to a string, no terminal);
* :func:`run` subscribes to whatever topics of that shape appear on the domain (rescanning
  every second, so nodes may come and go, and a new run resets its DG), redraws a few
  times a second and leaves cleanly on Ctrl-C.

THD: from the plant's abc samples (``/<dg>/plant_truth``, channel ``v_abc``) when that
topic is published, else from the measurement (``v_a`` rebuilt from v_d, v_q and the Park
angle theta, sampled at 1/T_s, so only harmonics below its Nyquist frequency count).
Either way over the most recent window that holds a whole number of cycles and samples
(lrmpc_ros.common.metrics.thd, the same DFT as the run summary).
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lrmpc_ros.apps.monitor import graph as G
from lrmpc_ros.apps.monitor import units as U
from lrmpc_ros.common import codec as C
from lrmpc_ros.common import metrics, topics
from lrmpc_ros.common.status import MISSED, STATUS_CODES, STATUS_NAMES, is_fallback_code
from lrmpc_ros.common.timegrid import cycles_per_exact_window

MISSED_CODE = STATUS_CODES[MISSED]
STATE_ORDER = ("v_d", "v_q", "i_fd", "i_fq", "u")

FRAME_SEPARATOR = "-" * 78  # between frames when the output is not a terminal
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
ANSI = {
    "OK": "\x1b[32m",
    "WARN": "\x1b[33m",
    "ERROR": "\x1b[31m",
    "STALE": "\x1b[90m",
    "dim": "\x1b[90m",
    "bold": "\x1b[1m",
    "reset": "\x1b[0m",
}


class Ring:
    """The last ``capacity`` rows of a (n, width) float stream."""

    def __init__(self, capacity: int, width: int):
        self.buf = np.zeros((capacity, width))
        self.n = 0  # rows written in total
        self.capacity = capacity

    def extend(self, rows: np.ndarray) -> None:
        rows = np.atleast_2d(rows)
        m = rows.shape[0]
        if m >= self.capacity:
            self.buf[:] = rows[-self.capacity :]
            self.n += m
            # keep the ring consistent: the next write position is n % capacity
            self.buf = np.roll(self.buf, self.n % self.capacity, axis=0)
            return
        i = self.n % self.capacity
        first = min(m, self.capacity - i)
        self.buf[i : i + first] = rows[:first]
        if first < m:
            self.buf[: m - first] = rows[first:]
        self.n += m

    def __len__(self) -> int:
        return min(self.n, self.capacity)

    def last(self, k: int) -> np.ndarray:
        k = min(k, len(self))
        if k <= 0:
            return self.buf[:0]
        end = self.n % self.capacity
        idx = (np.arange(end - k, end)) % self.capacity
        return self.buf[idx]

    def clear(self) -> None:
        self.n = 0


@dataclass
class DGState:
    name: str
    # measurement
    step: int | None = None
    t: float | None = None
    v_dq: np.ndarray | None = None
    i_o: np.ndarray | None = None
    theta: float | None = None
    last_meas: float | None = None  # wall s
    meas_dt: float | None = None
    # reference (topic) and the one the controller used (status r)
    ref_topic: np.ndarray | None = None
    omega: float | None = None
    ref_status: np.ndarray | None = None
    # controller status
    status: int | None = None
    status_counts: Counter = field(default_factory=Counter)
    steps: int = 0
    last_status_step: int | None = None
    step_us: deque = field(default_factory=lambda: deque(maxlen=2000))
    gp_mean: np.ndarray | None = None
    gp_radius: np.ndarray | None = None
    margins: dict[str, float] = field(default_factory=dict)
    last_status: float | None = None
    # plant truth
    last_truth: float | None = None
    truth_step: int | None = None
    fine_dt: float | None = None
    missed_plant: int = 0
    # buffers
    pq: deque = field(default_factory=lambda: deque(maxlen=4000))
    meas_abc: Ring = field(default_factory=lambda: Ring(8192, 3))
    truth_abc: Ring = field(default_factory=lambda: Ring(65536, 3))
    meas_step: int | None = None

    def reset(self) -> None:
        fresh = DGState(self.name)
        self.__dict__.update(fresh.__dict__)


@dataclass
class NodeStatus:
    name: str
    level: int
    message: str
    values: dict[str, str]
    wall: float


@dataclass
class DashboardState:
    f0: float = 60.0
    thd_cycles: int = 3  # at least this many cycles (rounded up to an exact window)
    max_order: int = 50
    domain_id: int | None = None
    dgs: dict[str, DGState] = field(default_factory=dict)
    nodes: dict[str, NodeStatus] = field(default_factory=dict)
    clock: float | None = None
    now: float = 0.0  # wall time of the frame (time.monotonic)
    stale_s: float = 2.0
    topics: int = 0

    def dg(self, name: str) -> DGState:
        d = self.dgs.get(name)
        if d is None:
            d = self.dgs[name] = DGState(name)
        return d

    # ---- ingestion (decoded messages) -------------------------------------------------
    def on_measurement(self, dg: str, names: Sequence[str], values, wall: float) -> None:
        d = self.dg(dg)
        ix = C.decode(names, values)
        try:
            step = int(ix["step"])
            t = float(ix["t"])
            vd, vq = float(ix["v_d"]), float(ix["v_q"])
            iod, ioq = float(ix["i_od"]), float(ix["i_oq"])
        except (KeyError, TypeError):
            return
        if d.step is not None and step < d.step:
            d.reset()  # a new run
        if d.t is not None and d.step is not None and step > d.step:
            d.meas_dt = (t - d.t) / (step - d.step)
        theta = float(ix["theta"]) if "theta" in ix else None
        if d.meas_step is not None and step != d.meas_step + 1:
            d.meas_abc.clear()
            d.pq.clear()
        d.meas_step = step
        d.step, d.t, d.theta = step, t, theta
        d.v_dq = np.array([vd, vq])
        d.i_o = np.array([iod, ioq])
        d.last_meas = wall
        d.pq.append((1.5 * (vd * iod + vq * ioq), 1.5 * (vq * iod - vd * ioq)))
        if theta is not None:
            c, s = math.cos(theta), math.sin(theta)
            alpha, beta = c * vd - s * vq, s * vd + c * vq
            r3 = math.sqrt(3.0) / 2.0
            d.meas_abc.extend(
                np.array([[alpha, -0.5 * alpha + r3 * beta, -0.5 * alpha - r3 * beta]])
            )

    def on_reference(self, dg: str, names: Sequence[str], values, wall: float) -> None:
        d = self.dg(dg)
        vals = dict(zip(names, (float(x) for x in values), strict=False))
        if "v_d" in vals and "v_q" in vals:
            d.ref_topic = np.array([vals["v_d"], vals["v_q"]])
        d.omega = vals.get("omega", d.omega)

    def on_status(self, dg: str, names: Sequence[str], values, wall: float) -> None:
        """A controller_status row, or a block of rows (``k[0]``, ``k[1]``, ...)."""
        d = self.dg(dg)
        for r in C.rows(names, values, "k"):
            k = int(r["k"]) if "k" in r else None
            if k is not None and d.last_status_step is not None and k < d.last_status_step:
                d.reset()
            d.last_status_step = k
            d.steps += 1
            d.last_status = wall
            if "status" in r:
                code = int(r["status"])
                d.status = code
                d.status_counts[code] += 1
            if "step_time_us" in r:
                d.step_us.append(float(r["step_time_us"]))
            for key, attr in (
                ("r", "ref_status"),
                ("gp_mean", "gp_mean"),
                ("gp_radius", "gp_radius"),
            ):
                a = r.get(key)
                if isinstance(a, np.ndarray) and a.size >= 2:
                    setattr(d, attr, np.asarray(a, dtype=float).reshape(-1)[:2].copy())
            for key, val in r.items():
                if key.startswith("margin.") and not isinstance(val, np.ndarray):
                    d.margins[key[len("margin.") :]] = float(val)

    def on_truth(self, dg: str, names: Sequence[str], values, wall: float) -> None:
        """A plant_truth row or block: the fine abc samples (``v_abc``: (3, substeps))."""
        d = self.dg(dg)
        for r in C.rows(names, values, "step"):
            step = int(r["step"]) if "step" in r else None
            if step is not None and d.truth_step is not None and step != d.truth_step + 1:
                d.truth_abc.clear()  # a gap (or a new run): the window must be contiguous
            d.truth_step = step
            d.last_truth = wall
            if float(r.get("missed", 0.0) or 0.0) > 0:
                d.missed_plant += 1
            abc = r.get("v_abc")
            if isinstance(abc, np.ndarray) and abc.ndim == 2 and abc.shape[0] == 3:
                d.truth_abc.extend(abc.T)
            tf = r.get("t_fine")
            if isinstance(tf, np.ndarray) and tf.size >= 2:
                d.fine_dt = float(tf.reshape(-1)[1] - tf.reshape(-1)[0])

    def on_diagnostics(self, statuses, wall: float) -> None:
        """``statuses``: iterable of (name, level, message, {key: value})."""
        for name, level, message, values in statuses:
            self.nodes[name] = NodeStatus(name, int(level), message, dict(values), wall)

    def on_clock(self, t: float) -> None:
        self.clock = t


# ------------------------------------------------------------------------------------
# derived values (pure)
# ------------------------------------------------------------------------------------
def _exact_window(f0: float, fs: float, min_cycles: int) -> tuple[int, int] | None:
    """(cycles, samples) of the smallest exact window >= min_cycles, or None."""
    if not (fs > 0 and f0 > 0):
        return None
    m0 = cycles_per_exact_window(f0, fs)
    if m0 > 1000:
        return None
    m = m0 * max(1, math.ceil(min_cycles / m0))
    n = int(round(m * fs / f0))
    return m, n


def running_thd(
    d: DGState, f0: float, min_cycles: int = 3, max_order: int = 50
) -> tuple[float | None, str]:
    """(THD [%] mean of the three phases, where it came from) over the latest window."""
    for src, ring, dt in (("abc", d.truth_abc, d.fine_dt), ("meas", d.meas_abc, d.meas_dt)):
        if dt is None or dt <= 0 or len(ring) == 0:
            continue
        fs = 1.0 / dt
        w = _exact_window(f0, fs, min_cycles)
        if w is None:
            continue
        m, n = w
        if n > ring.capacity:
            continue
        if len(ring) < n:
            return None, f"{src}: {len(ring) * dt * f0:.1f}/{m} cycles"
        order = min(max_order, int((n / (2 * m)) - 1e-9))
        if 2 * order * m >= n:
            order -= 1
        if order < 2:
            continue
        x = ring.last(n).T
        try:
            thd = float(np.mean(metrics.thd(x, fs, f0, order)))
        except ValueError:
            continue
        label = f"{src}, {m} cyc" + (f", h<={order}" if order < max_order else "")
        return thd, label
    return None, "no samples"


def _median_p99(a) -> tuple[float | None, float | None]:
    x = np.fromiter(a, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None, None
    return float(np.median(x)), float(np.percentile(x, 99))


def _pq(d: DGState, f0: float) -> tuple[float | None, float | None]:
    if not d.pq:
        return None, None
    n = len(d.pq)
    if d.meas_dt and d.meas_dt > 0:
        n = min(n, max(1, int(round(1.0 / (f0 * d.meas_dt)))))
    last = list(d.pq)[-n:]
    return float(np.mean([p for p, _ in last])), float(np.mean([q for _, q in last]))


# ------------------------------------------------------------------------------------
# rendering (pure: state -> text)
# ------------------------------------------------------------------------------------
def _f(v, fmt: str = "{:.3f}", width: int = 9) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        text = "-"
    else:
        text = fmt.format(v)
    return f"{text:>{width}}"


def _age(now: float, t: float | None) -> str:
    if t is None:
        return "never"
    a = max(0.0, now - t)
    return f"{a:.1f} s" if a < 100 else f"{a:.0f} s"


def _paint(text: str, style: str, color: bool) -> str:
    return f"{ANSI[style]}{text}{ANSI['reset']}" if color and style in ANSI else text


def render(
    state: DashboardState, color: bool = False, title: str = "lrmpc-monitor dashboard"
) -> str:
    """One frame of the dashboard as text (``color``: with ANSI colours)."""
    lines = [_header(state, color, title)]
    dgs = [state.dgs[k] for k in sorted(state.dgs)]
    if dgs:
        for section in (_voltage, _power, _gp, _control, _margins):
            lines += section(state, dgs, color)
    else:
        lines += [
            "",
            "waiting for /<dg>/measurement, /<dg>/controller_status or /<dg>/plant_truth ...",
        ]
    lines += _nodes(state, color)
    return "\n".join(lines)


def _header(state: DashboardState, color: bool, title: str) -> str:
    head = [title]
    if state.domain_id is not None:
        head.append(f"domain {state.domain_id}")
    sim = state.clock
    if sim is None:
        ts = [d.t for d in state.dgs.values() if d.t is not None]
        sim = max(ts) if ts else None
    head.append(f"sim t {sim:.6f} s" if sim is not None else "sim t -")
    head.append(f"{len(state.dgs)} DG{'s' if len(state.dgs) != 1 else ''}")
    return _paint("  |  ".join(head), "bold", color)


def _voltage(state: DashboardState, dgs: list[DGState], color: bool) -> list[str]:
    """v_d, v_q against their references, the running THD and the age of the last message."""
    lines = [
        "",
        _paint(
            f"{'VOLTAGE':<8}{'v_d [V]':>10}{'v_d* [V]':>10}{'v_q [V]':>10}"
            f"{'v_q* [V]':>10}{'THD [%]':>9}  {'(window)':<22}{'last msg':>9}",
            "bold",
            color,
        ),
    ]
    for d in dgs:
        ref = d.ref_status if d.ref_status is not None else d.ref_topic
        thd, src = running_thd(d, state.f0, state.thd_cycles, state.max_order)
        last = max(
            (t for t in (d.last_meas, d.last_status, d.last_truth) if t is not None),
            default=None,
        )
        stale = last is None or state.now - last > state.stale_s
        age = _paint(f"{_age(state.now, last):>9}", "STALE" if stale else "OK", color)
        lines.append(
            f"{d.name:<8}{_f(None if d.v_dq is None else d.v_dq[0], width=10)}"
            f"{_f(None if ref is None else ref[0], width=10)}"
            f"{_f(None if d.v_dq is None else d.v_dq[1], width=10)}"
            f"{_f(None if ref is None else ref[1], width=10)}"
            f"{_f(thd, width=9)}  {'(' + src + ')':<22}{age}"
        )
    return lines


def _power(state: DashboardState, dgs: list[DGState], color: bool) -> list[str]:
    """P, Q over the last cycle, the frequency of the reference, the load current."""
    lines = [
        "",
        _paint(
            f"{'POWER':<8}{'P [kW]':>10}{'Q [kvar]':>10}{'f [Hz]':>10}"
            f"{'i_od [A]':>10}{'i_oq [A]':>10}",
            "bold",
            color,
        ),
    ]
    for d in dgs:
        p, q = _pq(d, state.f0)
        f = d.omega / (2 * math.pi) if d.omega is not None else None
        lines.append(
            f"{d.name:<8}{_f(None if p is None else p / 1e3, '{:.2f}', 10)}"
            f"{_f(None if q is None else q / 1e3, '{:.2f}', 10)}"
            f"{_f(f, '{:.3f}', 10)}"
            f"{_f(None if d.i_o is None else d.i_o[0], '{:.2f}', 10)}"
            f"{_f(None if d.i_o is None else d.i_o[1], '{:.2f}', 10)}"
        )
    return lines


def _gp(state: DashboardState, dgs: list[DGState], color: bool) -> list[str]:
    """The GP mean predicted for the step and its 95 % band width."""
    lines = [
        "",
        _paint(
            f"{'GP':<8}{'i_od [A]':>10}{'band [A]':>10}{'i_oq [A]':>10}"
            f"{'band [A]':>10}   (mean predicted for the step, 95 % band width)",
            "bold",
            color,
        ),
    ]
    for d in dgs:
        mu, rad = d.gp_mean, d.gp_radius
        lines.append(
            f"{d.name:<8}{_f(None if mu is None else float(mu[0]), '{:.2f}', 10)}"
            f"{_f(None if rad is None else 2 * float(rad[0]), '{:.2f}', 10)}"
            f"{_f(None if mu is None else float(mu[1]), '{:.2f}', 10)}"
            f"{_f(None if rad is None else 2 * float(rad[1]), '{:.2f}', 10)}"
        )
    return lines


def _control(state: DashboardState, dgs: list[DGState], color: bool) -> list[str]:
    """The controller's last status, step time, fallbacks, missed steps, steps seen, and
    the command latency the plant measures."""
    lines = [
        "",
        _paint(
            f"{'CONTROL':<8}{'status':>10}{'step us':>10}{'p99 us':>10}"
            f"{'fallbacks':>10}{'missed':>8}{'steps':>9}{'latency us':>12}{'p99 us':>10}",
            "bold",
            color,
        ),
    ]
    for d in dgs:
        med, p99 = _median_p99(d.step_us)
        fb = sum(n for c, n in d.status_counts.items() if is_fallback_code(c))
        missed = max(d.status_counts.get(MISSED_CODE, 0), d.missed_plant)
        name = STATUS_NAMES.get(d.status, "-") if d.status is not None else "-"
        st = f"{name:>10}"
        if d.status is not None and is_fallback_code(d.status):
            st = _paint(st, "WARN", color)
        fbt = _paint(f"{fb:>10}", "WARN", color) if fb else f"{fb:>10}"
        lat, lat_p99 = command_latency(state, d.name)
        lines.append(
            f"{d.name:<8}{st}{_f(med, '{:.1f}', 10)}{_f(p99, '{:.1f}', 10)}"
            f"{fbt}{missed:>8}{d.steps:>9}{_f(lat, '{:.0f}', 12)}{_f(lat_p99, '{:.0f}', 10)}"
        )
    return lines


def command_latency(state: DashboardState, dg: str) -> tuple[float | None, float | None]:
    """(median, p99) [us] of ``dg``'s command latency over the plant's last 1000 steps
    (measurement published -> command at the plant), from the plant's health report on
    /diagnostics; (None, None) before it reports one."""
    for st in state.nodes.values():
        med = st.values.get(f"latency.{dg}.median_us")
        if med is not None:
            try:
                return float(med), float(st.values.get(f"latency.{dg}.p99_us", "nan"))
            except ValueError:
                return None, None
    return None, None


def _margins(state: DashboardState, dgs: list[DGState], color: bool) -> list[str]:
    """The tube tightening of each constraint (none without a tube controller)."""
    names = sorted(
        {m for d in dgs for m in d.margins},
        key=lambda m: (STATE_ORDER.index(m) if m in STATE_ORDER else 99, m),
    )
    if not names:
        return []
    hdr = "".join(f"{m + ' [' + U.unit_of('margin.' + m) + ']':>11}" for m in names)
    lines = ["", _paint(f"{'MARGINS':<8}{hdr}   (tube tightening)", "bold", color)]
    for d in dgs:
        lines.append(f"{d.name:<8}" + "".join(_f(d.margins.get(m), "{:.3f}", 11) for m in names))
    return lines


def _nodes(state: DashboardState, color: bool) -> list[str]:
    """Every /diagnostics status, STALE when it has not been repeated for a while."""
    if not state.nodes:
        return []
    lines = ["", _paint("NODES (/diagnostics)", "bold", color)]
    w = max(len(n) for n in state.nodes)
    for name in sorted(state.nodes):
        ns = state.nodes[name]
        lvl = LEVELS.get(ns.level, str(ns.level))
        if state.now - ns.wall > max(3.0, 3 * state.stale_s):
            lvl = "STALE"
        lines.append(
            f"  {_paint(f'{lvl:<5}', lvl, color)} {name:<{w}}  {ns.message[:80]:<40}"
            f"  {_age(state.now, ns.wall):>7}"
        )
    return lines


# ------------------------------------------------------------------------------------
# the live loop
# ------------------------------------------------------------------------------------
def add_arguments(p) -> None:
    p.add_argument("--rate", type=float, default=4.0, help="frames per second")
    p.add_argument("--f0", type=float, default=60.0, help="fundamental frequency [Hz]")
    p.add_argument("--cycles", type=int, default=3, help="THD over at least this many cycles")
    p.add_argument(
        "--no-truth",
        action="store_true",
        help="do not subscribe to plant_truth (less traffic; THD from measurement)",
    )
    p.add_argument(
        "--once",
        action="store_true",
        help="collect for --wait seconds, print one frame (no ANSI) and exit",
    )
    p.add_argument("--wait", type=float, default=3.0, help="seconds to collect with --once")
    p.add_argument("--no-color", action="store_true")


class LiveDashboard:
    """Subscriptions feeding a DashboardState; new topics picked up on :meth:`scan`."""

    def __init__(self, sess, state: DashboardState, truth: bool = True):
        self.sess = sess
        self.state = state
        self.truth = truth
        self.subs: dict[str, object] = {}

    def scan(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        node = self.sess.node
        graph = node.get_topic_names_and_types()
        self.state.topics = len(graph)
        handlers = {
            topics.MEASUREMENT: self.state.on_measurement,
            topics.STATUS: self.state.on_status,
            topics.REFERENCE: self.state.on_reference,
        }
        if self.truth:
            handlers[topics.TRUTH] = self.state.on_truth
        for name, types in graph:
            if name in self.subs or node.count_publishers(name) == 0:
                continue  # no publisher yet: its QoS is unknown, look again next scan
            if name == topics.DIAGNOSTICS and "diagnostic_msgs/msg/DiagnosticArray" in types:
                self.subs[name] = node.create_subscription(
                    DiagnosticArray,
                    name,
                    self._on_diag,
                    G.adapted_qos(node, name, depth=50, durability="volatile"),
                )
                continue
            if name == topics.CLOCK and "rosgraph_msgs/msg/Clock" in types:
                self.subs[name] = node.create_subscription(
                    Clock, name, self._on_clock, G.adapted_qos(node, name, 1, "volatile")
                )
                continue
            split = topics.split_dg_topic(name)
            if split is None or split[1] not in handlers:
                continue
            if "sensor_msgs/msg/JointState" not in types:
                continue
            dg, kind = split
            # transient-local where the publishers are: joining mid-run, the history the
            # project's writers keep fills the THD window and the counters at once
            self.subs[name] = node.create_subscription(
                JointState,
                name,
                self._joint(handlers[kind], dg),
                G.adapted_qos(node, name, depth=200, durability="auto"),
            )

    @staticmethod
    def _joint(handler, dg: str):
        mono = time.monotonic

        def cb(msg) -> None:
            handler(dg, msg.name, np.frombuffer(msg.position, dtype=np.float64), mono())

        return cb

    def _on_diag(self, msg) -> None:
        level = _level_of
        self.state.on_diagnostics(
            (
                (st.name, level(st.level), st.message, {kv.key: kv.value for kv in st.values})
                for st in msg.status
            ),
            time.monotonic(),
        )

    def _on_clock(self, msg) -> None:
        self.state.on_clock(msg.clock.sec + msg.clock.nanosec * 1e-9)


def _level_of(level) -> int:
    if isinstance(level, (bytes, bytearray)):
        return level[0] if level else 0
    return int(level)


def run(args, out=sys.stdout) -> int:
    state = DashboardState(f0=args.f0, thd_cycles=args.cycles)
    tty = out.isatty() and not args.once
    color = tty and not args.no_color
    period = 1.0 / max(0.2, args.rate)
    with G.session(args.domain_id, args.discovery) as s:
        state.domain_id = s.domain_id
        live = LiveDashboard(s, state, truth=not args.no_truth)
        t0 = time.monotonic()
        next_scan = next_frame = t0
        if tty:
            out.write("\x1b[?25l\x1b[2J")
        try:
            while not s.stop.stop:
                now = time.monotonic()
                if now >= next_scan:
                    live.scan()
                    next_scan = now + 1.0
                if args.once:
                    if now - t0 >= args.wait:
                        state.now = time.monotonic()
                        print(render(state, color=False), file=out, flush=True)
                        break
                elif now >= next_frame:
                    state.now = now
                    frame = render(state, color=color)
                    if tty:
                        out.write("\x1b[H" + frame.replace("\n", "\x1b[K\n") + "\x1b[K\x1b[J")
                    else:  # a pipe or a file: frames one after another
                        out.write(frame + "\n" + FRAME_SEPARATOR + "\n")
                    out.flush()
                    next_frame = now + period
                s.spin_once(min(0.05, max(0.0, min(next_frame, next_scan) - time.monotonic())))
        except BrokenPipeError:
            pass
        finally:
            if tty:
                out.write("\x1b[?25h\n")
                out.flush()
    return 0
