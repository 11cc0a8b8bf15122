"""Start and stop the node processes of a ROS-mode run; never leave one behind.

Each node runs in its own process and its own process group (``start_new_session``), so
stopping it also stops anything it started (e.g. a GP refit worker process). Three lines
of defence against orphans:

1. :meth:`ProcessSet.stop` (also from ``__exit__``, so on errors and Ctrl-C): SIGINT to
   each group (rclpy shuts down cleanly), SIGTERM after ``grace_s``, SIGKILL after that.
2. ``PR_SET_PDEATHSIG`` = SIGTERM, set in the child between fork and exec: if the
   orchestrator dies without cleaning up (SIGKILL, crash), the kernel signals every
   node. The setting survives the exec of the node's interpreter and the ROS wheels'
   bootstrapper re-exec (same PID). Linux only; elsewhere only 1. applies.
3. The children are started before the orchestrator creates its own DDS participant, so
   the fork happens while the orchestrator has no middleware threads.

Node output (stdout and stderr) goes to ``<log_dir>/<node>.log``; the tail is quoted when
a node dies.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lrmpc_ros.common.params_file import dump_params

PR_SET_PDEATHSIG = 1
PACKAGE = "lrmpc_ros"

try:  # resolved in the parent: nothing but a plain C call happens after fork
    _prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):  # pragma: no cover
    _prctl = None


def _child_setup(parent_pid: int) -> None:  # runs in the child, between fork and exec
    if _prctl is not None:
        _prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)


@dataclass
class NodeLaunch:
    """One node process: its ROS name, executable (console script or module) and params."""

    name: str  # fully qualified ROS node name, e.g. /dg1/lrmpc
    executable: str  # console script (plant_sim, gp_estimator, lrmpc)
    module: str  # fallback: python -m module
    namespace: str = "/"
    node_name: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    #: a composed process (``--compose``): the nodes it runs, in one executor; ``name``,
    #: ``module`` are then the container's, ``params`` unused
    members: tuple[NodeLaunch, ...] = ()

    @property
    def label(self) -> str:
        return self.name.strip("/").replace("/", "_") or "node"


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Flat dotted ROS parameter names -> nested mapping (the params-file layout)."""
    out: dict[str, Any] = {}
    for key, v in flat.items():
        parts = key.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        if isinstance(v, tuple):
            v = list(v)
        d[parts[-1]] = v
    return out


def write_params_file(path: Path, params: dict[str, dict[str, Any]]) -> Path:
    """A ROS 2 params file, one section per node (``params[node_fqn]``: its flat
    parameters; floats keep their exact repr)."""
    sections = {fqn: {"ros__parameters": _nest(p)} for fqn, p in params.items()}
    path.write_text(dump_params(sections))
    return path


def node_command(launch: NodeLaunch, params_path: Path) -> list[str]:
    """The command line of a node process: its console script (else ``python -m``) with
    its namespace and name; of a composed process, the container module with its
    members as ``executable@namespace`` (each node finds its section of the params file
    by its fully qualified name)."""
    if launch.members:
        # -P: not the working directory first on sys.path (``-m`` would put it there, and a
        # launch from inside another checkout then ran that checkout's nodes)
        cmd = [sys.executable, "-P", "-m", launch.module]
        cmd += [f"{m.executable}@{m.namespace}" for m in launch.members]
        return cmd + ["--ros-args", "--params-file", str(params_path)]
    exe = find_executable(launch.executable)
    cmd = [exe] if exe else [sys.executable, "-P", "-m", launch.module]
    cmd += ["--ros-args"]
    if launch.namespace not in ("", "/"):
        cmd += ["-r", f"__ns:={launch.namespace}"]
    if launch.node_name:
        cmd += ["-r", f"__node:={launch.node_name}"]
    return cmd + ["--params-file", str(params_path)]


def executable_dirs() -> list[Path]:
    """Where this install's console scripts are: next to the interpreter (a venv's bin),
    ``<prefix>/lib/lrmpc_ros`` of the interpreter's prefix (setup.cfg installs them there)
    and of the package's ament prefix (a colcon install: where ``ros2 run`` looks)."""
    dirs = [Path(sys.executable).parent, Path(sys.prefix) / "lib" / PACKAGE]
    try:
        from ament_index_python.packages import get_package_prefix

        dirs.append(Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE)
    except (ImportError, LookupError, OSError):  # no ament index, or not registered in it
        pass
    return dirs


def find_executable(name: str) -> str | None:
    """The console script ``name`` of this install (see :func:`executable_dirs`), or None:
    the caller then runs its module (``python -m``), never a same-named script found
    elsewhere on PATH."""
    for d in executable_dirs():
        cand = d / name
        if cand.is_file() and os.access(cand, os.X_OK):
            return str(cand)
    return None


DISCOVERY = ("localhost", "subnet")
#: the environment variable through which Fast DDS (2.x) reads its XML profiles
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def default_interface_address() -> str:
    """The IPv4 address of the interface of this host's default route (a UDP socket is
    connected, nothing is sent); ValueError when there is none (or only loopback)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("198.51.100.1", 9))  # TEST-NET-2: a route lookup only
            addr = s.getsockname()[0]
        except OSError as exc:
            raise ValueError(f"no default route ({exc}); give --interface ADDRESS") from None
    if addr.startswith("127.") or addr == "0.0.0.0":
        raise ValueError("no interface besides loopback; give --interface ADDRESS")
    return addr


def dds_profile(discovery: str, directory: Path, interface: str | None = None) -> Path:
    """The Fast DDS profile of a run: localhost, config/dds/localhost.xml as shipped;
    subnet, config/dds/subnet.xml with the interface's address (``interface``, else the
    default route's), written into ``directory``."""
    import ipaddress

    from lrmpc_ros.common.config_paths import config_dir

    if discovery not in DISCOVERY:
        raise ValueError(f"discovery must be one of {DISCOVERY}, got {discovery!r}")
    shipped = config_dir() / "dds" / f"{discovery}.xml"
    if discovery == "localhost":
        return shipped
    addr = interface or default_interface_address()
    try:
        ipaddress.IPv4Address(addr)
    except ValueError:
        raise ValueError(f"--interface must be an IPv4 address, got {addr!r}") from None
    directory.mkdir(parents=True, exist_ok=True)
    out = directory / "dds_subnet.xml"
    out.write_text(shipped.read_text().replace("{interface}", addr))
    return out


def child_env(domain_id: int, profile: Path | None = None) -> dict[str, str]:
    """Environment of the node processes: own domain, unbuffered output and, with a Fast
    DDS ``profile`` (:func:`dds_profile`), only the transports it names: the discovery
    range is then left at SYSTEM_DEFAULT (LOCALHOST would add rmw's own transports on
    every interface). Without one, localhost discovery (the tests' in-process nodes)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_STATIC_PEERS"] = ""
    if profile is not None:
        env[PROFILES_ENV] = str(profile)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    else:
        env.pop(PROFILES_ENV, None)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("FASTDDS_BUILTIN_TRANSPORTS", None)  # the profile decides the transports
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    # two cores shared by four processes: BLAS thread pools would only fight for them
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")
    return env


@dataclass
class Running:
    launch: NodeLaunch
    proc: subprocess.Popen
    log_path: Path
    params_path: Path
    started: float

    @property
    def pid(self) -> int:
        return self.proc.pid

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


class ProcessSet:
    """The node processes of one run (a context manager that always stops them)."""

    def __init__(self, env: dict[str, str], params_dir: Path, log_dir: Path, grace_s: float = 5.0):
        self.env = env
        self.params_dir = Path(params_dir)
        self.log_dir = Path(log_dir)
        self.grace_s = grace_s
        self.procs: list[Running] = []
        self.stopping = False

    def __enter__(self) -> ProcessSet:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self, launch: NodeLaunch) -> Running:
        self.params_dir.mkdir(parents=True, exist_ok=True)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        members = launch.members or (launch,)
        params_path = write_params_file(
            self.params_dir / f"{launch.label}.yaml", {m.name: m.params for m in members}
        )
        cmd = node_command(launch, params_path)
        log_path = self.log_dir / f"{launch.label}.log"
        parent = os.getpid()
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                cmd,
                env=self.env,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=lambda: _child_setup(parent),
                close_fds=True,
            )
        r = Running(launch, proc, log_path, params_path, time.monotonic())
        self.procs.append(r)
        return r

    def dead(self) -> list[Running]:
        """Processes that have exited (while they were supposed to run)."""
        return [r for r in self.procs if r.proc.poll() is not None]

    def pids(self) -> list[int]:
        return [r.pid for r in self.procs]

    def stop(self) -> dict[str, int | None]:
        """Stop every process group: SIGINT, then SIGTERM, then SIGKILL. Exit codes."""
        self.stopping = True
        self._signal_all(signal.SIGINT)
        if not self._wait(self.grace_s):
            self._signal_all(signal.SIGTERM)
            if not self._wait(2.0):
                self._signal_all(signal.SIGKILL)
                self._wait(5.0)
        # anything the nodes started in their groups goes too
        for r in self.procs:
            _killpg(r.pid, signal.SIGKILL)
        return {r.launch.name: r.proc.returncode for r in self.procs}

    def _signal_all(self, sig) -> None:
        for r in self.procs:
            if r.proc.poll() is None:
                _killpg(r.pid, sig)

    def _wait(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(r.proc.poll() is not None for r in self.procs):
                return True
            time.sleep(0.02)
        return all(r.proc.poll() is not None for r in self.procs)


def _killpg(pgid: int, sig) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def alive(pid: int) -> bool:
    """True if a process with this PID exists and is not a zombie (via /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state not in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    except OSError:  # pragma: no cover - no /proc: fall back to signal 0
        try:
            os.kill(pid, 0)
            return True
        except OSError:
            return False


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far (from /proc), None if unavailable."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
        return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def group_members(pgid: int) -> list[int]:
    """PIDs (not zombies) whose process group is ``pgid`` (scans /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                rest = f.read().rsplit(")", 1)[1].split()
            state, pg = rest[0], int(rest[2])
        except (OSError, IndexError, ValueError):
            continue
        if pg == pgid and state not in ("Z", "X"):
            out.append(int(entry))
    return out
