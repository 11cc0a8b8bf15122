"""Shared fixtures and helpers. ROS tests (marker ``ros``) skip cleanly when rclpy cannot be
imported.

Network rule: every test process keeps DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE =
LOCALHOST, no static peers), and every ROS test gets a domain id of its own from one
allocation, 60-99 or LRMPC_TEST_DOMAINS="lo-hi" (inclusive), split between the
pytest-xdist workers, so tests never see each other's nodes nor anything outside this
host:

* ``ros_domain``: the fixture (the id, also set in this process's environment);
* :func:`next_ros_domain`: the same allocation where a fixture does not fit (a
  module-scoped system under test);
* :func:`ros_env`: the environment of a child process on that domain;
* :func:`script_command`: how to run one of the package's console scripts.
"""

from __future__ import annotations

import itertools
import os
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from lrmpc_ros.apps.orchestrator.processes import child_env, find_executable

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.pop("ROS_LOCALHOST_ONLY", None)

try:
    import rclpy  # noqa: F401

    ROS_AVAILABLE, ROS_SKIP_REASON = True, ""
except ImportError as _exc:  # pragma: no cover - depends on the environment
    ROS_AVAILABLE = False
    ROS_SKIP_REASON = f"rclpy not importable ({_exc}); ROS 2 tests skipped"

DATA = Path(__file__).parent / "data"
_LO, _HI = (int(x) for x in os.environ.get("LRMPC_TEST_DOMAINS", "60-99").split("-"))


def _worker_range(lo: int, hi: int) -> tuple[int, int]:
    """The part of [lo, hi] of this pytest-xdist worker (``make test`` runs two): the
    workers' ranges are disjoint, so their runs never share a domain; the whole range
    without xdist."""
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    size = (hi - lo + 1) // max(count, 1)
    if count <= 1 or size < 1:
        return lo, hi
    return lo + index * size, lo + (index + 1) * size - 1


_LO, _HI = _worker_range(_LO, _HI)
_N = _HI - _LO + 1
_OFFSET = os.getpid() % _N  # two pytest runs at once rarely collide
_DOMAINS = itertools.cycle([_LO + (_OFFSET + i) % _N for i in range(_N)])


def pytest_collection_modifyitems(config, items):
    if ROS_AVAILABLE:
        return
    skip = pytest.mark.skip(reason=ROS_SKIP_REASON)
    for item in items:
        if "ros" in item.keywords:
            item.add_marker(skip)


def with_duration(scenario: Path | str, duration: float, directory: Path) -> Path:
    """A copy of the scenario file ``scenario`` in ``directory`` with its duration set:
    for runs that must still be going when a test signals or kills something."""
    data = yaml.safe_load(Path(scenario).read_text())
    data["duration"] = duration
    path = Path(directory) / f"{Path(scenario).stem}-{duration:g}s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def next_ros_domain() -> int:
    """The next domain id of this test run's range (see the module docstring)."""
    return next(_DOMAINS)


def ros_env(domain: int) -> dict[str, str]:
    """The environment of a child process on ``domain`` (localhost discovery, no static
    peers, unbuffered output). An lrmpc-launch started with it gives its own nodes its
    DDS profile (config/dds/)."""
    return child_env(domain)


def script_command(name: str, module: str) -> list[str]:
    """The console script ``name`` as installed (a venv's bin, ``<prefix>/lib/lrmpc_ros``
    as for ``ros2 run`` and ``colcon test``), else ``python -m module``: never skipped."""
    exe = find_executable(name)
    return [exe] if exe else [sys.executable, "-m", module]


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A ROS domain id of its own for this test; also set in the environment."""
    d = next_ros_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


@pytest.fixture
def ros_context(ros_domain):
    """An initialised rclpy Context on the test's own domain (shut down afterwards)."""
    if not ROS_AVAILABLE:
        pytest.skip(ROS_SKIP_REASON)
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


@pytest.fixture
def data_dir() -> Path:
    return DATA


# ------------------------------------------------------------------------------------
# the ROS-mode nodes spun in-process in one executor (fast, deterministic)
# ------------------------------------------------------------------------------------
# The nodes get exactly the parameters the orchestrator would write into their params files
# (plan_nodes), and the collector node, the run context, the wait for readiness, the
# collection loop and the record rebuild are the orchestrator's: a run here exercises the
# same code as --mode ros minus the processes.
@pytest.fixture
def ros_spin(ros_context):
    """``ros_spin(scenario_path, controller, ...) -> Run`` on the test's own context."""
    return lambda *a, **kw: spin_run(ros_context, *a, **kw)


def _node_class(executable: str):
    """The node class behind each executable of setup.py; ValueError for another name."""
    if executable == "plant_sim":
        from plant_sim_node.node import PlantSimNode

        return PlantSimNode
    if executable == "gp_estimator":
        from lrmpc_ros.nodes.gp_node import GPEstimatorNode

        return GPEstimatorNode
    if executable == "lrmpc":
        from lrmpc_ros.nodes.lrmpc_node import LrmpcNode

        return LrmpcNode
    if executable == "droop":
        from droop_node.node import DroopNode

        return DroopNode
    raise ValueError(f"no node class for the executable {executable!r}")


@dataclass
class Run:
    scenario: Any
    record: Any
    info: dict
    collector: Any  # the RunCollection the collector node filled
    nodes: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    run_id: str = ""


def spin_run(
    ctx,
    scenario_path,
    controller: str = "pi",
    seed: int = 0,
    settings=None,
    overrides: dict[str, dict[str, Any]] | None = None,
    skip=(),
    timeout_s: float = 120.0,
    opt=None,
    taps=(),
    extra_nodes=None,
) -> Run:
    """Run a scenario with the nodes in one executor; ``overrides[node_fqn]`` adds params,
    ``skip`` leaves nodes out (e.g. the GP, to test the estimate timeout); ``timeout_s``
    bounds the start-up and any stretch without a new step; ``extra_nodes(ctx, run_id)``
    gives more nodes to spin with them (e.g. a fault injector on the run's domain)."""
    from rclpy.parameter import Parameter

    from lrmpc_ros.apps.orchestrator.collection import RunCollection
    from lrmpc_ros.apps.orchestrator.collector_node import CollectorNode
    from lrmpc_ros.apps.orchestrator.context import RunContext
    from lrmpc_ros.apps.orchestrator.planning import (
        RosOptions,
        is_network,
        new_run_id,
        plan_nodes,
    )
    from lrmpc_ros.apps.orchestrator.rebuild import build_record
    from lrmpc_ros.apps.orchestrator.ros_mode import collect_until_complete, wait_until_ready
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(scenario_path)
    settings = settings or default_settings(sc.dg_names, controller)
    opt = replace(
        opt or RosOptions(), startup_timeout_s=timeout_s, stall_timeout_s=timeout_s, progress=False
    )
    opt = replace(opt, run_id=opt.run_id or new_run_id())
    launches = [
        n
        for n in plan_nodes(sc, str(scenario_path), controller, seed, settings, opt)
        if n.name not in skip
    ]
    controllers = any(n.executable == "lrmpc" for n in launches)
    collection = RunCollection(
        sc.dg_names, sc.n_steps, bus_truth=is_network(sc), status=controllers, run_id=opt.run_id
    )
    nodes = {}
    with RunContext(ctx.get_domain_id(), context=ctx) as run:
        run.open_ros()
        for launch in launches:
            params = dict(launch.params, **(overrides or {}).get(launch.name, {}))
            nodes[launch.name] = _node_class(launch.executable)(
                context=ctx,
                namespace=launch.namespace,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
            )
            run.add_node(nodes[launch.name])
        collector = CollectorNode(collection, ctx, taps, announce=True)
        run.add_node(collector)
        for node in extra_nodes(ctx, opt.run_id) if extra_nodes else ():
            run.add_node(node)
        # without controllers the plant is never "ready" (its command subscriptions stay
        # unmatched): then only the collector's own subscriptions are waited for
        wait_until_ready(run, collector, ["/plant_sim"] if controllers else [], timeout_s)
        wall, _ = collect_until_complete(run, collector, sc.T_s, opt)
        rec, info = build_record(collection, sc, controller, seed)
    return Run(sc, rec, info, collection, nodes, wall, opt.run_id)
