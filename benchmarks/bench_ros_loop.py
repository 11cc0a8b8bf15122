"""Benchmark: the lockstep loop over DDS beside its floor, in one run (not a timed test).

    .venv/bin/python benchmarks/bench_ros_loop.py --controller lrmpc --steps 4000
    .venv/bin/python benchmarks/bench_ros_loop.py --controller lrmpc --compose all

Runs the ROS mode (lrmpc-launch --mode ros; ``--compose dg|all`` as lrmpc-launch) on a
single-DG scenario and, in the same run and with the same process layout, its **floor**:
the same lockstep message pattern with no computation (a plant that answers a command
with the next measurement, a GP that answers a measurement with an estimate of the
shipped size, a controller that sends a command once the measurement and the estimate of
a step are in; JointState with the real channel names, the project's QoS and Fast DDS
loopback profile, EventsExecutor). It prints wall time per simulated 250 us step, the
real-time factor of both, and their ratio (real loop / floor), then where the time goes:

* command latency: plant publishes measurement k -> command k back at the plant (two DDS
  hops, the controller's wait and callback, the executor wake-ups), median/p99;
* controller callback: estimate lookup, controller.step, command published (``compute``),
  of which the controller core itself is ``step_time_us``;
* plant: sim.step and the measurement publish (critical), plus the truth/clock publish;
* CPU per simulated step of every process (from /proc).

Network rule: own domain (default 97), every socket on loopback (config/dds/localhost.xml).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
#: the floor's nodes, in start order (the plant last: it starts the loop once matched)
FLOOR_ROLES = ("gp", "lrmpc", "plant")


def short_scenario(base: str, steps: int, tmp: Path) -> str:
    """A copy of scenario ``base`` cut to ``steps`` steps (THD window: the whole run)."""
    from lrmpc_ros.common.config_paths import scenario_path

    data = yaml.safe_load(Path(scenario_path(base)).read_text())
    T_s = 250e-6
    data["name"] = f"{data['name']}-bench{steps}"
    data["duration"] = steps * T_s
    data["loads"] = [ld for ld in data.get("loads", []) if ld["t_on"] < steps * T_s]
    data.setdefault("metrics", {})["thd_window"] = [0.0, 0.05] if steps >= 200 else "auto"
    p = tmp / f"{data['name']}.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


# ------------------------------------------------------------------------------------
# the floor: the lockstep message pattern without computation
# ------------------------------------------------------------------------------------
def floor_gp(est_names):
    """Answers measurement k with an estimate FOR k+1 of ``est_names`` channels."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.ros_common import qos, wire

    gp = Node("gp_estimator", namespace="/dg1")
    est = wire.JointStateSerializer("dg1/dq", est_names)
    pub = gp.create_publisher(JointState, "gp_estimate", qos.LOCKSTEP)
    values = np.zeros(len(est_names))
    reader = wire.JointStateReader()

    def on_measurement(data):
        values[0] = reader.read(data).values[0] + 1
        pub.publish(est.fill(0.0, values))

    gp.create_subscription(JointState, "measurement", on_measurement, qos.LOCKSTEP_IN, raw=True)
    return gp


def floor_controller():
    """Sends command k once measurement k and (k > 0) the estimate FOR k are in."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.common import signals
    from lrmpc_ros.ros_common import qos, wire

    ctl = Node("lrmpc", namespace="/dg1")
    cmd = wire.JointStateSerializer("dg1/dq", signals.COMMAND_CHANNELS)
    pub = ctl.create_publisher(JointState, "command", qos.LOCKSTEP)
    state = {"meas": None, "est": -1}
    meas_reader, est_reader = wire.JointStateReader(), wire.JointStateReader()

    def release():
        k = state["meas"]
        if k is not None and (k == 0 or state["est"] >= k):
            state["meas"] = None
            pub.publish(cmd.fill(0.0, (float(k), 0.0, 0.0)))

    def on_measurement(data):
        state["meas"] = int(meas_reader.read(data).values[0])
        release()

    def on_estimate(data):
        state["est"] = int(est_reader.read(data).values[0])
        release()

    ctl.create_subscription(JointState, "measurement", on_measurement, qos.LOCKSTEP_IN, raw=True)
    ctl.create_subscription(JointState, "gp_estimate", on_estimate, qos.LOCKSTEP_IN, raw=True)
    return ctl


def floor_plant(steps: int, done: dict):
    """Publishes measurement 0 once matched, then k+1 on command k; after ``steps``
    puts the wall time per step into ``done['us_per_step']``."""
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from lrmpc_ros.common import signals
    from lrmpc_ros.ros_common import qos, wire

    plant = Node("plant_sim")
    meas = wire.JointStateSerializer("dg1/dq", signals.MEASUREMENT_CHANNELS)
    pub = plant.create_publisher(JointState, "/dg1/measurement", qos.LOCKSTEP)
    values = np.zeros(len(signals.MEASUREMENT_CHANNELS))
    clock = {"k": 0, "t0": None}
    reader = wire.JointStateReader()

    def publish(k):
        values[0] = k
        pub.publish(meas.fill(0.0, values))

    def on_command(data):
        k = int(reader.read(data).values[0])
        if k != clock["k"]:
            return
        clock["k"] = k + 1
        if k + 1 < steps:
            publish(k + 1)
        else:
            done["us_per_step"] = 1e6 * (time.perf_counter() - clock["t0"]) / steps

    sub = plant.create_subscription(
        JointState, "/dg1/command", on_command, qos.LOCKSTEP_IN, raw=True
    )

    def start():  # once both readers of the measurement and the command's writer match
        if clock["t0"] is None and sub.get_publisher_count() and pub.get_subscription_count() > 1:
            time.sleep(0.5)
            clock["t0"] = time.perf_counter()
            publish(0)

    plant.create_timer(0.05, start)
    return plant


def floor_nodes(roles, steps: int, done: dict) -> list:
    """The floor's rclpy nodes of ``roles`` (of FLOOR_ROLES) on the default context."""
    from lrmpc_ros.nodes.estimate_codec import EstimateLayout

    hyper = ("length_scale", "signal_std", "sigma_n")  # the size of the shipped estimate
    est_names = EstimateLayout(7, ("se", "se"), (hyper, hyper)).names()
    make = {
        "gp": lambda: floor_gp(est_names),
        "lrmpc": floor_controller,
        "plant": lambda: floor_plant(steps, done),
    }
    return [make[r]() for r in roles]


def floor_main(roles, steps: int) -> int:
    """One process of the floor: ``roles`` in one EventsExecutor; the plant's process
    prints ``{"us_per_step": ...}`` and ends the run."""
    import rclpy

    from lrmpc_ros.ros_common.node import make_executor

    rclpy.init()
    done: dict = {}
    nodes = floor_nodes(roles, steps, done)
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    try:
        while rclpy.ok() and "us_per_step" not in done:
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    if "us_per_step" in done:
        print(json.dumps({"us_per_step": done["us_per_step"]}), flush=True)
    executor.shutdown()
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_floor(steps: int, domain_id: int, compose: str, timeout_s: float = 300.0) -> float:
    """Wall time per step [us] of the floor in the process layout of ``compose`` (''
    every node its own process, 'dg' the DG's two together, 'all' one process)."""
    from lrmpc_ros.apps.orchestrator.processes import child_env, dds_profile

    env = child_env(domain_id, dds_profile("localhost", Path(tempfile.gettempdir())))
    groups = {
        "": [(r,) for r in FLOOR_ROLES],
        "dg": [("gp", "lrmpc"), ("plant",)],
        "all": [FLOOR_ROLES],
    }[compose]
    procs = []
    try:
        for roles in groups:
            cmd = [sys.executable, __file__, "--floor-roles", ",".join(roles)]
            cmd += ["--steps", str(steps)]
            procs.append(
                subprocess.Popen(
                    cmd, env=env, stdout=subprocess.PIPE, text=True, start_new_session=True
                )
            )
        out, _ = procs[-1].communicate(timeout=timeout_s)  # the plant's process
        return float(json.loads(out.strip().splitlines()[-1])["us_per_step"])
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()


# ------------------------------------------------------------------------------------
# the real loop
# ------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single-dg-harmonic")
    ap.add_argument("--controller", default="lrmpc")
    ap.add_argument("--steps", type=int, default=2000, help="cut the scenario to this many steps")
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--compose", default="", choices=("", "dg", "all"), help="as lrmpc-launch")
    ap.add_argument("--clock-every", type=int, default=4)
    ap.add_argument("--truth-every", type=int, default=10)
    ap.add_argument(
        "--gp",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a GP setting (YAML value), e.g. --gp refit_interval=0",
    )
    ap.add_argument("--no-floor", action="store_true", help="the real loop only")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--floor-roles", default=None, help=argparse.SUPPRESS)  # a floor process
    return ap


def run_loop(a) -> dict:
    """The real loop (lrmpc-launch --mode ros) and its figures."""
    from lrmpc_ros.apps.orchestrator.planning import RosOptions
    from lrmpc_ros.apps.orchestrator.ros_mode import run_ros
    from lrmpc_ros.apps.orchestrator.settings import dg_settings
    from lrmpc_ros.common.config_paths import config_dir
    from plant_sim_node.scenario import load_scenario

    with tempfile.TemporaryDirectory() as tmp:
        path = short_scenario(a.scenario, a.steps, Path(tmp))
        sc = load_scenario(path)
        files = [config_dir() / "lrmpc.yaml", config_dir() / "gp_estimator.yaml"]
        settings = {dg: dg_settings(files, dg, a.controller) for dg in sc.dg_names}
        for s in settings.values():
            for kv in a.gp:
                key, _, value = kv.partition("=")
                s["gp_estimator"][key] = yaml.safe_load(value)
        opt = RosOptions(
            domain_id=a.domain_id,
            clock_every_steps=a.clock_every,
            truth_every_steps=a.truth_every,
            progress=False,
            compose=a.compose,
        )
        res = run_ros(sc, path, a.controller, 0, settings, opt)
    plant = res.ros.get("plant", {})
    if not plant:
        raise RuntimeError(f"run {res.status}: {res.message}")
    steps = int(plant["steps"])
    wall = float(plant["wall_time_s"])
    dg = sc.dg_names[0]
    out = {
        "scenario": sc.name,
        "controller": a.controller,
        "compose": a.compose or "none",
        "steps": steps,
        "status": res.status,
        "wall_per_step_us": 1e6 * wall / steps,
        "real_time_factor": steps * sc.T_s / wall,
        "command_latency_us": {
            k: float(plant[f"latency.{dg}.{k}_us"]) for k in ("median", "p99", "max")
        },
        "plant_step_critical_us": float(plant["timing.step_critical_us"]),
        "plant_advance_us": float(plant["timing.advance_us"]),
    }
    flags = res.ros.get("node_flags", {}).get(dg, {})
    for key in ("compute_us", "estimate_wait_us"):
        if flags.get(key):
            out[f"controller_{key}"] = flags[key]
    if res.record is not None:
        st = res.record.dgs[dg]["step_time_us"]
        out["controller_step_us"] = {
            "median": float(np.median(st)),
            "p99": float(np.percentile(st, 99)),
        }
    out["cpu_us_per_step"] = {
        k: (round(1e6 * v / steps, 1) if v is not None else None) for k, v in res.cpu_s.items()
    }
    return out


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if a.floor_roles is not None:
        return floor_main(a.floor_roles.split(","), a.steps)
    out = run_loop(a)
    if not a.no_floor:
        floor = run_floor(a.steps, a.domain_id, a.compose)
        out["floor_us_per_step"] = floor
        out["floor_real_time_factor"] = 250.0 / floor
        out["ratio_real_to_floor"] = out["wall_per_step_us"] / floor
    print(json.dumps(out, indent=2))
    print(
        f"real loop {out['wall_per_step_us']:.0f} us/step (RTF {out['real_time_factor']:.3f})"
        + (
            f", floor {floor:.0f} us/step (RTF {250.0 / floor:.3f}): "
            f"ratio real / floor {out['ratio_real_to_floor']:.2f}"
            if not a.no_floor
            else ""
        ),
        file=sys.stderr,
    )
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
