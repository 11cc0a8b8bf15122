"""Shared fixtures. ROS tests (marker ``ros``) skip cleanly when rclpy cannot be imported.

Network rule: every test process keeps DDS on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE =
LOCALHOST, no static peers) and each ROS test gets its own domain id from 60-99
(``ros_domain``), so tests never see each other's nodes nor anything outside this host.
"""

from __future__ import annotations

import itertools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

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
# ROS domains of the tests: 60-99, or LRMPC_TEST_DOMAINS="lo-hi" (inclusive)
_LO, _HI = (int(x) for x in os.environ.get("LRMPC_TEST_DOMAINS", "60-99").split("-"))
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


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    """A ROS domain id of its own (60-99, see LRMPC_TEST_DOMAINS) for this test; also set
    in the environment."""
    d = next(_DOMAINS)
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
# (plan_nodes) and the recorder is the orchestrator's, so a run here exercises the same code
# as --mode ros minus the processes.
@pytest.fixture
def ros_spin(ros_context):
    """``ros_spin(scenario_path, controller, ...) -> Run`` on the test's own context."""
    return lambda *a, **kw: spin_run(ros_context, *a, **kw)


def _node_class(executable: str):
    if executable == "plant_sim":
        from plant_sim_node.node import PlantSimNode

        return PlantSimNode
    if executable == "gp_estimator":
        from lrmpc_ros.nodes.gp_node import GPEstimatorNode

        return GPEstimatorNode
    from lrmpc_ros.nodes.lrmpc_node import LrmpcNode

    return LrmpcNode


@dataclass
class Run:
    scenario: Any
    record: Any
    info: dict
    collector: Any
    nodes: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0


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
) -> Run:
    """Run a scenario with the nodes in one executor; ``overrides[node_fqn]`` adds params,
    ``skip`` leaves nodes out (e.g. the GP, to test the estimate timeout)."""
    from rclpy.parameter import Parameter

    from lrmpc_ros.apps.orchestrator.ros_mode import (
        RosOptions,
        build_record,
        make_collector,
        plan_nodes,
    )
    from lrmpc_ros.apps.orchestrator.settings import default_settings
    from lrmpc_ros.ros_common.node import make_executor
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(scenario_path)
    settings = settings or default_settings(sc.dg_names, controller)
    opt = opt or RosOptions()
    nodes = {}
    ex = make_executor(ctx)
    try:
        for launch in plan_nodes(sc, str(scenario_path), controller, seed, settings, opt):
            if launch.name in skip:
                continue
            params = dict(launch.params, **(overrides or {}).get(launch.name, {}))
            cls = _node_class(launch.executable)
            node = cls(
                context=ctx,
                namespace=launch.namespace,
                parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
            )
            nodes[launch.name] = node
            ex.add_node(node)
        col = make_collector(sc.dg_names, sc.n_steps, ctx, taps)
        ex.add_node(col)
        deadline = time.monotonic() + timeout_s
        controllers = any(n.endswith("/lrmpc") for n in nodes)
        if controllers:
            matched, complete = col.matched, col.complete

            def plant_ok():
                return col.ready.get("/plant_sim")
        else:  # no controller: nothing publishes controller_status, the plant is never "ready"

            def matched():
                return all(
                    s.get_publisher_count() >= 1
                    for s in col.subs
                    if not s.topic_name.endswith("controller_status")
                )

            def complete():
                return col.done is not None and min(col.truth_steps.values()) >= col.done_steps()

            def plant_ok():
                return "/plant_sim" in col.diag

        while not (plant_ok() and matched()):
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, f"not ready: {col.diag}"
        col.start()
        t0 = time.perf_counter()
        while not complete():
            ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < deadline, (
                f"run did not complete: {col.steps_recorded()} steps, done={col.done}"
            )
        wall = time.perf_counter() - t0
        rec, info = build_record(col, sc, controller, seed)
        return Run(sc, rec, info, col, nodes, wall)
    finally:
        ex.shutdown()
        for n in nodes.values():
            n.destroy_node()
