"""One run context for every ROS entry point: what a run holds, and gives back at the end.

A temp dir (``lrmpc-ros-<pid>-*``: the params files, the subnet DDS profile, and the
node logs unless a log dir is given), the nodes' environment (own domain, the Fast DDS
profile of the discovery range: config/dds/), their processes,
an rclpy Context on that domain with an executor, the nodes added to it, and
``os.environ`` as it was. ``run_ros``, ``run_dg`` and the test harness (which brings its
own rclpy Context and runs the nodes in-process) all use it::

    with RunContext(domain_id, "localhost") as run:
        run.start(launches)          # processes first: fork while we have no DDS threads
        run.open_ros()               # our own participant
        run.add_node(node)
        while ...: run.spin_once(0.05); run.check_alive("during start-up")
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import sys
import tempfile
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from lrmpc_ros.apps.orchestrator.processes import (
    PROFILES_ENV,
    NodeLaunch,
    ProcessSet,
    alive,
    child_env,
    dds_profile,
)
from lrmpc_ros.ros_common.node import make_executor

#: environment variables rclpy reads when our own participant is created
ROS_ENV = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", PROFILES_ENV)
TMP_PREFIX = "lrmpc-ros-"


class RunFailed(RuntimeError):
    """The run could not complete (a node died, start-up or progress timed out);
    ``node``: the node that died, if one did."""

    def __init__(self, message: str, node: str | None = None):
        super().__init__(message)
        self.node = node


class Terminated(KeyboardInterrupt):
    """SIGTERM (systemd, docker stop, a CI timeout) or Ctrl-C during a run: the run ends
    ``interrupted`` with its summary; ``signum`` for the exit code 128 + signum.

    ``requested`` keeps the signal until the run has handled it: raised inside the
    executor's C++ dispatch, the exception reaches Python as pybind11's RuntimeError
    ("Unable to convert call argument ..."; measured, a SIGTERM mid-run then ended the run
    "failed", exit 1) or is lost in a callback (measured, a Ctrl-C mid-run was ignored and
    the run ended "ok", exit 0), so :meth:`RunContext.spin_once` raises it again."""

    requested: int | None = None
    deferred = False  # while the run is cleaned up: remember, do not raise

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__()
        self.signum = int(signum)

    @classmethod
    def raise_now(cls, signum: int = signal.SIGTERM) -> None:
        """The signal handler: remember the request, raise (unless deferred)."""
        cls.requested = int(signum)
        if not cls.deferred:
            raise cls(signum)

    @classmethod
    @contextlib.contextmanager
    def deferring(cls):
        """A signal during the clean-up (the nodes' stop, the summary) must not abort it:
        measured, a SIGTERM that came while the nodes were stopped after a completed run
        ended the launcher with a traceback, no summary and exit 1."""
        before, cls.deferred = cls.deferred, True
        try:
            yield
        finally:
            cls.deferred = before


class RunContext:
    """Temp dir, environment, processes, rclpy context and executor of one run.

    ``context``: an rclpy Context that is already initialised (the test harness); it is
    used as it is and not shut down here, and no DDS profile is set. ``interface``: the
    address ``discovery='subnet'`` binds to (None: the default route's).
    """

    def __init__(
        self,
        domain_id: int,
        discovery: str = "localhost",
        log_dir: str | os.PathLike | None = None,
        context: Context | None = None,
        interface: str | None = None,
    ):
        self.domain_id = int(domain_id)
        self.tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-"))
        try:
            profile = None if context is not None else dds_profile(discovery, self.tmp, interface)
        except ValueError:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        self.env = child_env(self.domain_id, profile)
        self.own_log_dir = log_dir is None
        self.log_dir = self.tmp / "logs" if log_dir is None else Path(log_dir)
        self.procs = ProcessSet(self.env, self.tmp / "params", self.log_dir)
        self.context = context
        self._own_context = context is None
        self.executor = None
        self.nodes: list = []
        self._saved_env: dict[str, str | None] = {}

    def __enter__(self) -> RunContext:
        return self

    def __exit__(self, *exc) -> None:
        with Terminated.deferring():
            self.close()

    # ---- processes --------------------------------------------------------------------
    def start(self, launches: list[NodeLaunch]) -> None:
        """Start the node processes (before our own participant exists: fork without
        middleware threads), one line each on stderr."""
        for launch in launches:
            r = self.procs.start(launch)
            print(f"  started {launch.name} (pid {r.pid})", file=sys.stderr, flush=True)

    def check_alive(self, phase: str) -> None:
        """RunFailed naming the first node process that exited, its code and last output."""
        dead = self.procs.dead()
        if dead:
            r = dead[0]
            raise RunFailed(
                f"node {r.launch.name} (pid {r.pid}) exited with code {r.proc.returncode} "
                f"{phase}; last output:\n{r.tail()}",
                node=r.launch.name,
            )

    def stop_processes(self) -> dict[str, int | None]:
        """Stop every node process (idempotent); their exit codes."""
        return self.procs.stop()

    def keep_logs(self) -> str:
        """Copy the node logs out of the temp dir (before it goes); where they went."""
        if not self.own_log_dir or not self.log_dir.is_dir():
            return ""
        dst = Path(tempfile.gettempdir()) / f"lrmpc-ros-logs-{os.getpid()}"
        try:
            shutil.copytree(self.log_dir, dst, dirs_exist_ok=True)
        except OSError:
            return ""
        return f"\n(node logs: {dst})"

    # ---- our own participant ----------------------------------------------------------
    def open_ros(self) -> None:
        """An rclpy Context on the run's domain (with the nodes' discovery settings) and
        an executor on it."""
        if self._own_context:
            for k in ROS_ENV:
                self._saved_env[k] = os.environ.get(k)
                if k in self.env:
                    os.environ[k] = self.env[k]
                else:
                    os.environ.pop(k, None)
            self.context = Context()
            # no rclpy signal handlers: they shut the context down on SIGINT / SIGTERM
            # before Python's handler runs (the run then failed on the shut-down context
            # and the signal's exception came during the clean-up: exit 1); the launcher's
            # own handlers (Terminated) end the run instead
            rclpy.init(
                context=self.context,
                domain_id=self.domain_id,
                signal_handler_options=SignalHandlerOptions.NO,
            )
        self.executor = make_executor(self.context)

    def add_node(self, node) -> None:
        self.nodes.append(node)
        self.executor.add_node(node)

    def spin_once(self, timeout_s: float) -> None:
        try:
            self.executor.spin_once(timeout_sec=timeout_s)
        except (RuntimeError, ExternalShutdownException):
            if Terminated.requested is not None:  # the signal's exception, wrapped
                raise Terminated(Terminated.requested) from None
            raise
        if Terminated.requested is not None:  # the signal's exception, lost in a callback
            raise Terminated(Terminated.requested)

    def close(self) -> None:
        """Everything in reverse: processes, executor, nodes, context, environment, temp dir."""
        self.stop_processes()
        if self.executor is not None:
            self.executor.shutdown()
            self.executor = None
        for node in self.nodes:
            node.destroy_node()
        self.nodes = []
        if self._own_context and self.context is not None:
            self.context.try_shutdown()
            self.context = None
        for k, v in self._saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._saved_env = {}
        shutil.rmtree(self.tmp, ignore_errors=True)


def remove_stale_tmp_dirs() -> None:
    """Temp dirs of launchers that died without cleaning up (SIGKILL): their PID is gone."""
    for d in Path(tempfile.gettempdir()).glob(f"{TMP_PREFIX}*-*"):
        m = re.fullmatch(rf"{TMP_PREFIX}(\d+)-\w+", d.name)
        if m and d.is_dir() and not alive(int(m.group(1))):
            shutil.rmtree(d, ignore_errors=True)
