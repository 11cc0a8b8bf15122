"""``lrmpc-launch --mode ros``: every node its own process (or, ``opt.compose``, the nodes
of a DG or all of them in one), the data collected over DDS.

Sequence of :func:`run_ros`: plan the nodes (planning.py; ``external_dgs`` are left to
:func:`run_dg` on another machine), start them (one params file each, in the run
context's temp dir; grouped into processes by :func:`planning.group_processes`), create
the collector node, wait until every node reports on
/diagnostics that its subscriptions have matched publishers (and the collector's have
too), publish /plant/start, record /<dg>/controller_status and /<dg>/plant_truth until
/plant/done and every step has arrived, stop the processes, and rebuild a RunRecord
equal to the in-process one (rebuild.py): nothing goes through a shared filesystem. If
a node dies, the run ends with status "failed" naming it (exit code, last log lines);
with ``external_dgs`` a node of such a DG that falls silent on /diagnostics for
``opt.heartbeat_timeout_s`` ends it the same way, naming the DG. Ctrl-C and SIGTERM end it
"interrupted". However it ends, the steps recorded so far become its record.
``opt.taps`` (collector_node.Tap) get the raw wire bytes of the topics they ask for as
they arrive: ``lrmpc-launch --record`` writes a rosbag2 of every topic of the run through
one.

Every run has an id (``opt.run_id``, else a new random one) that all its nodes get and
their messages carry; the collection takes only that run's messages, so several runs can
share a domain. ``--only-dg`` (:func:`run_dg`) learns the id of the run it joins from the
orchestrator's latched /plant/run announcement.
"""

from __future__ import annotations

import signal
import sys
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from lrmpc_ros.apps.orchestrator.collection import RunCollection
from lrmpc_ros.apps.orchestrator.collector_node import CollectorNode
from lrmpc_ros.apps.orchestrator.context import (
    RunContext,
    RunFailed,
    Terminated,
    remove_stale_tmp_dirs,
)
from lrmpc_ros.apps.orchestrator.planning import (
    RosOptions,
    dg_of,
    group_processes,
    is_network,
    new_run_id,
    plan_nodes,
)
from lrmpc_ros.apps.orchestrator.processes import ProcessSet, cpu_seconds
from lrmpc_ros.apps.orchestrator.progress import Progress
from lrmpc_ros.apps.orchestrator.rebuild import build_record, node_flags
from lrmpc_ros.apps.orchestrator.settings import run_design_table
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.control.design_table import TABLE_ENV

#: how long one spin of the orchestrator's executor waits for work [s]
SPIN_S = 0.05


@dataclass
class RosRunResult:
    record: RunRecord | None
    timing: dict[str, float]
    status: str  # ok | failed | interrupted
    message: str = ""
    failed_node: str | None = None
    signum: int | None = None  # interrupted: the signal (2 Ctrl-C, 15 SIGTERM)
    run_id: str = ""
    pids: list[int] = field(default_factory=list)
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    ros: dict[str, Any] = field(default_factory=dict)  # node counters, missed steps, ...
    cpu_s: dict[str, float | None] = field(default_factory=dict)  # CPU time during the run
    tmp_dir: str = ""  # params files (removed at the end)


def run_ros(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    opt: RosOptions | None = None,
    on_started=None,
) -> RosRunResult:
    """Run ``scenario`` with one process per node; see the module docstring.

    ``on_started(processes)`` is called once the run has started (tests use it to kill a
    node mid-run).
    """
    opt = opt or RosOptions()
    unknown = sorted(set(opt.external_dgs) - set(scenario.dg_names))
    if unknown:
        return RosRunResult(
            record=None,
            timing={},
            status="failed",
            message=f"--external-dgs: unknown DG(s) {unknown}; the scenario "
            f"has {list(scenario.dg_names)}",
        )
    remove_stale_tmp_dirs()
    opt = replace(opt, run_id=opt.run_id or new_run_id())
    planned = plan_nodes(scenario, scenario_arg, controller, seed, settings, opt)
    collection = RunCollection(
        scenario.dg_names, scenario.n_steps, bus_truth=is_network(scenario), run_id=opt.run_id
    )
    result = RosRunResult(record=None, timing={}, status="failed", run_id=opt.run_id)
    external = [n.name for n in planned if dg_of(n) in opt.external_dgs]
    t_launch = time.perf_counter()
    with RunContext(opt.domain_id, opt.discovery, opt.log_dir, interface=opt.interface) as run:
        result.tmp_dir = str(run.tmp)
        try:
            table = run_design_table(scenario, controller, settings, run.tmp)
            if table is not None:  # designs the nodes would each search: found here once
                run.env[TABLE_ENV] = str(table)
            run.start(group_processes([n for n in planned if n.name not in external], opt.compose))
            result.pids = run.procs.pids()
            run.open_ros()
            collector = CollectorNode(collection, run.context, opt.taps, announce=True)
            run.add_node(collector)
            wait_until_ready(run, collector, [n.name for n in planned], opt.startup_timeout_s)
            startup_s = time.perf_counter() - t_launch
            wall, result.cpu_s = collect_until_complete(
                run, collector, scenario.T_s, opt, on_started, external
            )
            result.timing = {"wall_time_s": wall, "startup_s": startup_s}
            result.status = "ok"
        except RunFailed as exc:
            result.status, result.message, result.failed_node = "failed", str(exc), exc.node
        except KeyboardInterrupt as exc:
            Terminated.requested = None  # handled: the shutdown below spins on
            result.signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
            name = "SIGTERM" if result.signum == signal.SIGTERM else "Ctrl-C"
            result.status, result.message = "interrupted", f"interrupted ({name})"
        except Exception as exc:  # noqa: BLE001 - the run still ends with its summary
            result.status = "failed"
            result.message = f"orchestrator error: {exc!r}\n{traceback.format_exc(limit=6)}"
        finally:
            with Terminated.deferring():
                result.exit_codes = run.stop_processes()
                _finish(result, collection, scenario, controller, seed)
                if result.status != "ok":
                    result.message += run.keep_logs()
    return result


def wait_until_ready(run: RunContext, collector: CollectorNode, nodes, timeout_s: float) -> None:
    """Spin until every node of ``nodes`` reports ``ready`` on /diagnostics and the
    collector's own subscriptions are matched; RunFailed on a dead node or the timeout."""
    collection = collector.collection
    deadline = time.monotonic() + timeout_s
    while True:
        run.spin_once(SPIN_S)
        run.check_alive("during start-up")
        not_ready = [n for n in nodes if not collection.is_ready(n)]
        if not not_ready and collector.matched():
            return
        if time.monotonic() > deadline:
            detail = ", ".join(
                f"{n}: {collection.diag.get(n, {}).get('_message', 'not seen')}" for n in not_ready
            )
            raise RunFailed(
                f"start-up timed out after {timeout_s} s "
                f"({detail or 'recorder subscriptions not matched'})"
            )


def collect_until_complete(
    run: RunContext,
    collector: CollectorNode,
    T_s: float,
    opt: RosOptions,
    on_started=None,
    external=(),
) -> tuple[float, dict[str, float | None]]:
    """Publish /plant/start and spin until the collection is complete: (wall time of the
    run [s], CPU seconds per process over it). RunFailed on a dead node, a silent node of
    ``external`` (run elsewhere: its heartbeat, :func:`check_heartbeats`), when no step has
    arrived for ``opt.stall_timeout_s`` or the last ones not ``opt.drain_timeout_s``
    after /plant/done."""
    collection = collector.collection
    cpu_start = _cpu_times(run.procs)
    collector.start()
    t0 = time.perf_counter()
    if on_started is not None:
        on_started(run.procs)
    bar = Progress(collection.n_steps, T_s, enabled=opt.progress)
    last_n, last_change, done_at = -1, time.monotonic(), None
    while not collection.complete():
        run.spin_once(SPIN_S)
        phase = f"at t_sim = {collection.steps_recorded() * T_s * 1e3:.2f} ms"
        run.check_alive(phase)
        check_heartbeats(collection, external, opt.heartbeat_timeout_s, phase)
        n = collection.steps_recorded()
        bar.update(n)
        now = time.monotonic()
        if n != last_n:
            last_n, last_change = n, now
        elif now - last_change > opt.stall_timeout_s:
            raise RunFailed(f"no progress for {opt.stall_timeout_s} s at step {n}")
        if collection.done is not None:
            done_at = done_at or now
            if now - done_at > opt.drain_timeout_s:
                raise RunFailed(
                    f"plant done but only {n} of {collection.done_steps()} steps recorded"
                )
    bar.close(collection.steps_recorded())
    wall = time.perf_counter() - t0
    cpu_end = _cpu_times(run.procs)
    cpu = {
        k: (v - cpu_start[k]) if v is not None and cpu_start.get(k) is not None else None
        for k, v in cpu_end.items()
    }
    return wall, cpu


def check_heartbeats(collection: RunCollection, nodes, timeout_s: float, phase: str) -> None:
    """RunFailed naming the DG of the first of ``nodes`` (run on another machine) whose
    /diagnostics reports have not come for ``timeout_s`` (its process is not ours to see
    die: its silence is the sign)."""
    now = time.monotonic()
    for name in nodes:
        last = collection.seen_at.get(name)
        if last is not None and now - last > timeout_s:
            dg = name.strip("/").split("/")[0]
            raise RunFailed(
                f"DG {dg}: its node {name} (run elsewhere) sent no /diagnostics for "
                f"{now - last:.1f} s {phase}; it is gone",
                node=name,
            )


def _cpu_times(procs: ProcessSet) -> dict[str, float | None]:
    out = {r.launch.name: cpu_seconds(r.pid) for r in procs.procs}
    out["orchestrator"] = time.process_time()
    return out


def _finish(result: RosRunResult, collection: RunCollection, scenario, controller, seed) -> None:
    """The record and the ``ros`` section of a run that has ended, however it ended."""
    info = None
    try:
        result.record, info = build_record(collection, scenario, controller, seed)
    except Exception as exc:  # noqa: BLE001 - a partial record must not hide the cause
        if result.status == "ok":
            result.status = "failed"
            result.message = f"could not build the record: {type(exc).__name__}: {exc}"
    try:
        result.ros = ros_info(collection, info)
    except Exception as exc:  # noqa: BLE001 - the summary is written regardless
        result.ros = {"run_id": collection.run_id, "error": repr(exc)}


def ros_info(collection: RunCollection, info: dict | None) -> dict[str, Any]:
    """summary.json's ``ros`` section: node flags, coverage, the plant's done values
    (timings, missed steps) and every node's last /diagnostics values."""
    out: dict[str, Any] = {
        "run_id": collection.run_id,
        # messages on the recorded topics the orchestrator refused: other runs', malformed
        "refused_messages": {"foreign": collection.foreign, "bad": collection.bad},
        "node_flags": node_flags(collection),
    }
    if info is not None:
        out.update(steps_recorded=info["steps_recorded"], status_rows_missing=info["rows_missing"])
    done = collection.done_values()
    if done:
        out["plant"] = {k: v for k, v in done.items() if not k.startswith("event.")}
    out["nodes"] = {
        name: {k: v for k, v in d.items() if not k.startswith("_")}
        for name, d in sorted(collection.diag.items())
    }
    return out


def run_dg(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    dg: str,
    opt: RosOptions | None = None,
    linger_s: float = 2.0,
) -> int:
    """``lrmpc-launch --only-dg DG``: start the nodes of one DG only (the same nodes and
    parameters the orchestrator would start for it), for a run whose orchestrator was told
    ``--external-dgs DG``, in that run (``opt.run_id``, else the one its orchestrator
    announces: :func:`announced_run_id`); stop them ``linger_s`` after the run's
    /plant/done (so their last status rows reach the recorder), or when one dies, on
    Ctrl-C or SIGTERM. Returns the exit code."""
    opt = opt or RosOptions()
    if dg not in scenario.dg_names:
        print(
            f"lrmpc-launch: --only-dg: unknown DG {dg!r}; the scenario has "
            f"{list(scenario.dg_names)}",
            file=sys.stderr,
        )
        return 2
    code = 1
    with RunContext(opt.domain_id, opt.discovery, opt.log_dir, interface=opt.interface) as run:
        try:
            opt = replace(opt, run_id=opt.run_id or announced_run_id(run, opt))
            nodes = plan_nodes(scenario, scenario_arg, controller, seed, settings, opt)
            done = RunCollection((), scenario.n_steps, run_id=opt.run_id)  # /plant/done only
            run.start(group_processes([n for n in nodes if dg_of(n) == dg], opt.compose))
            run.open_ros()
            run.add_node(CollectorNode(done, run.context, name=f"lrmpc_launch_{dg}"))
            print(
                f"lrmpc-launch: nodes of {dg} up in run {opt.run_id}; waiting for the run to "
                "end (/plant/done)",
                file=sys.stderr,
                flush=True,
            )
            done_at = None
            while done_at is None or time.monotonic() - done_at < linger_s:
                run.spin_once(0.1)
                run.check_alive("before the run ended")
                if done.done is not None and done_at is None:
                    done_at = time.monotonic()
            code = 0
        except RunFailed as exc:
            print(f"lrmpc-launch: {exc}", file=sys.stderr)
        except KeyboardInterrupt as exc:
            Terminated.requested = None
            code = 128 + (exc.signum if isinstance(exc, Terminated) else signal.SIGINT)
    if code == 0:
        print(f"lrmpc-launch: run ended; nodes of {dg} stopped", file=sys.stderr)
    return code


def announced_run_id(run: RunContext, opt: RosOptions) -> str:
    """The id of the run this DG joins: what its orchestrator announces on /plant/run,
    read by a child interpreter on the run's domain and DDS profile (this process starts
    the nodes next, and must not fork with DDS threads about). RunFailed if no run, or
    more than one, is announced within ``opt.startup_timeout_s``."""
    import subprocess

    code = (
        "from lrmpc_ros.apps.orchestrator.ros_mode import print_run_ids; "
        f"print_run_ids({opt.domain_id}, {float(opt.startup_timeout_s)!r})"
    )
    p = subprocess.run(
        [sys.executable, "-c", code],
        env=run.env,
        capture_output=True,
        text=True,
        timeout=opt.startup_timeout_s + 30,
    )
    ids = sorted(set(p.stdout.split()))
    if len(ids) != 1:
        what = f"{len(ids)} runs ({', '.join(ids)})" if ids else "no run"
        detail = p.stderr.strip()[-300:]
        raise RunFailed(
            f"domain {opt.domain_id} announces {what} on /plant/run within "
            f"{opt.startup_timeout_s} s; start the orchestrator with --external-dgs, or "
            "name the run with --run-id" + (f" ({detail})" if detail else "")
        )
    return ids[0]


def print_run_ids(domain_id: int, timeout_s: float, settle_s: float = 1.0) -> None:
    """Print every run id announced on /plant/run of ``domain_id``: those that came within
    ``settle_s`` of the first (several orchestrators on one domain), or none by
    ``timeout_s``. Runs in the child interpreter of :func:`announced_run_id`."""
    from rclpy.node import Node
    from std_msgs.msg import String

    from lrmpc_ros.common import topics
    from lrmpc_ros.ros_common import qos
    from lrmpc_ros.ros_common.node import make_executor, ros_session

    ids: set[str] = set()
    with ros_session(domain_id=domain_id):
        node = Node("lrmpc_launch_run_probe")
        node.create_subscription(String, topics.RUN, lambda m: ids.add(m.data), qos.LATCHED_IN)
        executor = make_executor()
        executor.add_node(node)
        end, first = time.monotonic() + timeout_s, None
        while time.monotonic() < end and (first is None or time.monotonic() - first < settle_s):
            executor.spin_once(timeout_sec=0.1)
            if ids and first is None:
                first = time.monotonic()
        executor.shutdown()
        node.destroy_node()
    print("\n".join(sorted(ids)), flush=True)
