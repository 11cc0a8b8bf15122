"""One process for several nodes of a run (``lrmpc-launch --compose dg|all``).

    python -m lrmpc_ros.apps.orchestrator.container gp_estimator@/dg1 lrmpc@/dg1 \\
        --ros-args --params-file nodes.yaml

Each argument ``executable@namespace`` names a node (the executable of setup.py whose
node class it builds) and its namespace; the params file holds one section per node,
keyed by its fully qualified name (``/dg1/lrmpc``), which rclpy applies to that node
alone. The nodes stay separate rclpy Nodes that talk over their topics exactly as in
separate processes (same messages, same QoS, same run identity checks), but share one
DDS participant and one EventsExecutor (:func:`lrmpc_ros.ros_common.node.run_nodes`):
no process switch and no inter-process hop between them.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from lrmpc_ros.ros_common.node import run_nodes

#: executable -> (module, class) of its node
NODE_CLASSES = {
    "plant_sim": ("plant_sim_node.node", "PlantSimNode"),
    "gp_estimator": ("lrmpc_ros.nodes.gp_node", "GPEstimatorNode"),
    "lrmpc": ("lrmpc_ros.nodes.lrmpc_node", "LrmpcNode"),
    "droop": ("droop_node.node", "DroopNode"),
}


def node_class(executable: str) -> type:
    """The node class behind ``executable``; ValueError for a name not in NODE_CLASSES."""
    if executable not in NODE_CLASSES:
        raise ValueError(f"executable must be one of {sorted(NODE_CLASSES)}, got {executable!r}")
    module, name = NODE_CLASSES[executable]
    return getattr(importlib.import_module(module), name)


def parse_members(specs: Sequence[str]) -> list[tuple[str, str]]:
    """``executable@namespace`` arguments -> [(executable, namespace)]; ValueError if one
    is malformed or none given."""
    out = []
    for spec in specs:
        exe, sep, ns = spec.partition("@")
        if not sep or not ns.startswith("/"):
            raise ValueError(f"a member is executable@/namespace, got {spec!r}")
        node_class(exe)  # the name is checked before any node starts
        out.append((exe, ns))
    if not out:
        raise ValueError("no node given (executable@/namespace ...)")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    try:
        members = parse_members(remove_ros_args(argv)[1:])
    except ValueError as exc:
        print(f"[container] {exc}", file=sys.stderr, flush=True)
        return 2
    factories = [
        (
            f"{ns.rstrip('/')}/{exe}",
            lambda exe=exe, ns=ns: node_class(exe)(namespace=ns),
        )
        for exe, ns in members
    ]
    return run_nodes(factories, args=argv)


if __name__ == "__main__":
    sys.exit(main())
