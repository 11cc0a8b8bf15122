"""Which nodes a ROS-mode run starts, with which parameters (ROS-free).

The plant (``/plant_sim``) and per DG ``/<dg>/lrmpc``, with ``/<dg>/gp_estimator`` where
the controller uses the GP and ``/<dg>/droop`` in network scenarios: the same cores with
the same settings as the in-process run (:func:`run_inprocess`), so the two give the same
numbers. :class:`RosOptions` are the run's options (domain, discovery, plant mode,
timeouts, the run id); nothing here touches DDS.

Every node of a run gets the run's id (``run_id``, :func:`new_run_id`): its messages carry
it as their frame's prefix and it takes only messages that do, so two runs on one domain
never mix; and every per-DG node gets the DG's nominal parameters (``model.*``), from
which the bounds on what it takes follow (lrmpc_ros.common.bounds).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from droop_node.config import droop_config
from lrmpc_ros.apps.orchestrator.collection import DIAGNOSTIC_STATUS, JOINT_STATE
from lrmpc_ros.apps.orchestrator.processes import NodeLaunch
from lrmpc_ros.common import topics

DEFAULT_DOMAIN_ID = 42


@dataclass
class RosOptions:
    domain_id: int = DEFAULT_DOMAIN_ID
    discovery: str = "localhost"  # localhost | subnet
    plant_mode: str = "lockstep"  # lockstep | free
    real_time_factor: float = 0.1  # free mode
    plant_timeout_s: float = 5.0  # lockstep: command timeout
    estimate_timeout_s: float = 1.0  # lrmpc: wait for the GP estimate
    clock_every_steps: int = 4  # /clock at 1 kHz of simulated time
    truth_every_steps: int = 10  # steps per plant_truth block
    startup_timeout_s: float = 120.0  # all nodes up and matched
    stall_timeout_s: float = 60.0  # no step recorded for this long -> failed
    drain_timeout_s: float = 10.0  # after /plant/done, wait for the last rows
    #: a node of an external DG silent on /diagnostics for this long -> failed (its
    #: reports come twice a second)
    heartbeat_timeout_s: float = 10.0
    #: the run's identity ('' : a new one for each run; --only-dg: learned from /plant/run)
    run_id: str = ""
    #: --discovery subnet: the IPv4 address of the interface DDS uses (None: default route)
    interface: str | None = None
    log_dir: Path | None = None  # node logs (default: the temp dir, removed)
    progress: bool = True
    #: taps (collector_node.Tap) that get the raw wire bytes of the topics they ask for
    taps: list = field(default_factory=list)
    #: DGs whose nodes run elsewhere (another machine: ``lrmpc-launch --only-dg``); the
    #: orchestrator does not start them but waits for them like for its own
    external_dgs: tuple[str, ...] = ()
    #: processes: '' one per node (default, isolation), 'dg' one per DG (the plant on its
    #: own), 'all' every node in one; each process spins its nodes in one executor
    compose: str = ""


def new_run_id() -> str:
    """A random run id (64 bits, hex): what tells this run's messages from any other's."""
    return secrets.token_hex(8)


def model_params(scenario, dg: str) -> dict[str, float]:
    """``model.*``: the DG's nominal parameters, as every per-DG node gets them."""
    return {f"model.{k}": float(v) for k, v in scenario.dgs[dg].nominal.to_dict().items()}


def default_domain_id() -> int:
    """$ROS_DOMAIN_ID if it is a number, else DEFAULT_DOMAIN_ID."""
    try:
        return int(os.environ.get("ROS_DOMAIN_ID", DEFAULT_DOMAIN_ID))
    except ValueError:
        return DEFAULT_DOMAIN_ID


def scenario_param(scenario_arg: str | os.PathLike) -> str:
    """What the plant node gets as ``scenario``: an absolute path for a file, else the name."""
    p = Path(scenario_arg)
    if p.suffix in (".yaml", ".yml") and p.is_file():
        return str(p.resolve())
    return str(scenario_arg)


def is_network(scenario) -> bool:
    """A scenario with a ``network`` section: DGs sharing loads, with the droop layer."""
    return getattr(scenario, "network", None) is not None


def uses_estimator(scenario, controller: str) -> bool:
    """Whether the DGs run a GP estimator: always on a single-DG-per-load scenario, only
    for ``lrmpc`` (the one controller that uses it) in a network scenario."""
    return not is_network(scenario) or controller == "lrmpc"


def droop_config_of(scenario, dg: str):
    """The DroopConfig of ``dg`` (DG parameters < config/droop.yaml < the scenario's
    ``dgs.<dg>.droop``), as the in-process run builds it."""
    spec = scenario.dgs[dg]
    return droop_config(dg, spec.nominal, None, spec.droop)


def droop_params(scenario, dg: str) -> dict[str, Any]:
    """The droop node's parameters: every field of that DroopConfig (resolved)."""
    cfg = droop_config_of(scenario, dg)
    out: dict[str, Any] = {}
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = v if isinstance(v, str) else float(v)
    return out


def plant_launch(scenario_arg: str, seed: int, opt: RosOptions) -> NodeLaunch:
    """/plant_sim: the scenario, the seed and the plant options of ``opt``."""
    return NodeLaunch(
        name="/plant_sim",
        executable="plant_sim",
        module="plant_sim_node.node",
        node_name="plant_sim",
        params={
            "run_id": opt.run_id,
            "scenario": scenario_param(scenario_arg),
            "seed": int(seed),
            "mode": opt.plant_mode,
            "timeout_s": float(opt.plant_timeout_s),
            "real_time_factor": float(opt.real_time_factor),
            "autostart": False,
            "clock_every_steps": int(opt.clock_every_steps),
            "truth_every_steps": int(opt.truth_every_steps),
            "use_sim_time": False,
        },
    )


def controller_params(
    scenario, dg: str, controller: str, settings: Mapping[str, Any], opt: RosOptions
) -> dict[str, Any]:
    """/<dg>/lrmpc: the DG's controller settings, the scenario's reference and nominal
    parameters (``model.*``); in a network scenario it waits for the droop reference."""
    spec = scenario.dgs[dg]
    params = dict(settings.get("lrmpc", {}))
    params.update(
        {
            "run_id": opt.run_id,
            "controller": controller,
            "reference.v_d": float(spec.v_ref[0]),
            "reference.v_q": float(spec.v_ref[1]),
            "estimate_timeout_s": float(opt.estimate_timeout_s),
            "use_sim_time": True,
        }
    )
    if is_network(scenario):
        params.update(
            {"wait_for_reference": True, "wait_for_estimate": uses_estimator(scenario, controller)}
        )
    params.update(model_params(scenario, dg))
    return params


def dg_launches(
    scenario, dg: str, controller: str, settings: Mapping[str, Any], opt: RosOptions
) -> list[NodeLaunch]:
    """The nodes of one DG, in start order: droop (network), gp_estimator (if used), lrmpc."""
    ns = f"/{dg}"
    own = {"run_id": opt.run_id, **model_params(scenario, dg), "use_sim_time": True}
    out = []
    if is_network(scenario):
        out.append(
            NodeLaunch(
                name=f"{ns}/droop",
                executable="droop",
                module="droop_node.node",
                namespace=ns,
                params={**droop_params(scenario, dg), **own},
            )
        )
    if uses_estimator(scenario, controller):
        gp = {**settings.get("gp_estimator", {}), **own}
        out.append(
            NodeLaunch(
                name=f"{ns}/gp_estimator",
                executable="gp_estimator",
                module="lrmpc_ros.nodes.gp_node",
                namespace=ns,
                params=gp,
            )
        )
    out.append(
        NodeLaunch(
            name=f"{ns}/lrmpc",
            executable="lrmpc",
            module="lrmpc_ros.nodes.lrmpc_node",
            namespace=ns,
            params=controller_params(scenario, dg, controller, settings, opt),
        )
    )
    return out


def plan_nodes(
    scenario,
    scenario_arg: str,
    controller: str,
    seed: int,
    settings: Mapping[str, Mapping[str, Any]],
    opt: RosOptions,
) -> list[NodeLaunch]:
    """Every node of the run: the plant, then each DG's nodes (``settings[dg]``: that DG's
    lrmpc and gp_estimator parameters, as for the in-process run)."""
    nodes = [plant_launch(scenario_arg, seed, opt)]
    for dg in scenario.dg_names:
        nodes.extend(dg_launches(scenario, dg, controller, settings.get(dg, {}), opt))
    return nodes


def dg_of(launch: NodeLaunch) -> str:
    """The DG a node belongs to ('' for the plant)."""
    return launch.namespace.strip("/")


COMPOSE = ("", "dg", "all")
CONTAINER_MODULE = "lrmpc_ros.apps.orchestrator.container"


def group_processes(nodes: list[NodeLaunch], compose: str) -> list[NodeLaunch]:
    """The processes that run ``nodes``: each node its own (``compose`` ''), one process
    per DG with the plant alone ('dg'), or one for all ('all'). A composed process is a
    NodeLaunch of the container module whose ``members`` are its nodes, named
    ``/<dg>/composed`` or ``/composed``."""
    if compose not in COMPOSE:
        raise ValueError(f"compose must be one of {COMPOSE}, got {compose!r}")
    if not compose:
        return list(nodes)
    groups: dict[str, list[NodeLaunch]] = {}
    for n in nodes:
        groups.setdefault("" if compose == "all" else dg_of(n), []).append(n)
    out = []
    for dg, members in groups.items():
        if dg == "" and compose == "dg":  # the plant, on its own
            out.extend(members)
            continue
        name = f"/{dg}/composed" if dg else "/composed"
        out.append(
            NodeLaunch(
                name=name,
                executable="",
                module=CONTAINER_MODULE,
                namespace=f"/{dg}" if dg else "/",
                members=tuple(members),
            )
        )
    return out


#: message types of the run's topics (package/msg/Type), besides the collection's
STRING = "std_msgs/msg/String"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
ROSOUT = "/rosout"  # every node's log (rcl_interfaces/msg/Log)


def run_topics(scenario, controller: str) -> list[tuple[str, str]]:
    """(topic, type) of every topic the nodes of a run publish (what ``--record``
    records): per DG measurement, GP estimate (where the GP runs), droop reference
    (network scenarios), command, controller status and plant truth; the bus truth
    (network), /clock, /plant/run, /plant/start, /plant/done, /diagnostics and /rosout."""
    per_dg = [topics.MEASUREMENT]
    if uses_estimator(scenario, controller):
        per_dg.append(topics.ESTIMATE)
    if is_network(scenario):
        per_dg.append(topics.REFERENCE)
    per_dg += [topics.COMMAND, topics.STATUS, topics.TRUTH]
    out = [(topics.dg_topic(dg, t), JOINT_STATE) for dg in scenario.dg_names for t in per_dg]
    if is_network(scenario):
        out.append((topics.BUS_TRUTH, JOINT_STATE))
    return out + [
        (topics.CLOCK, "rosgraph_msgs/msg/Clock"),
        (topics.RUN, STRING),
        (topics.START, STRING),
        (topics.DONE, DIAGNOSTIC_STATUS),
        (topics.DIAGNOSTICS, DIAGNOSTIC_ARRAY),
        (ROSOUT, "rcl_interfaces/msg/Log"),
    ]
