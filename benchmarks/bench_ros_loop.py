"""Benchmark: the lockstep loop over DDS, every node its own process (not a timed test).

    .venv/bin/python benchmarks/bench_ros_loop.py --controller pi --steps 4000
    .venv/bin/python benchmarks/bench_ros_loop.py --controller lrmpc --scenario single-dg-harmonic

Runs the ROS mode (lrmpc-launch --mode ros) on a single-DG scenario and reports the wall
time per simulated 250 us step, the real-time factor, and where the time goes:

* round trip: plant publishes measurement k -> lrmpc computes -> command k back at the
  plant (two DDS hops, the controller's callback and the executor wake-ups);
* controller callback: estimate lookup, controller.step, command published (``compute``),
  of which the controller core itself is ``step_time_us``;
* plant: sim.step and the measurement publish (critical), plus the truth/clock publish.

Network rule: own domain (default 97), discovery on localhost only.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent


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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="single-dg-harmonic")
    ap.add_argument("--controller", default="pi")
    ap.add_argument("--steps", type=int, default=2000, help="cut the scenario to this many steps")
    ap.add_argument("--domain-id", type=int, default=97)
    ap.add_argument("--clock-every", type=int, default=4)
    ap.add_argument("--truth-every", type=int, default=10)
    ap.add_argument(
        "--gp-refit-mode",
        default=None,
        choices=("thread", "process", "sync"),
        help="override the GP's refit_mode (all modes give the same numbers)",
    )
    ap.add_argument(
        "--gp",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a GP setting (YAML value), e.g. --gp refit_interval=0",
    )
    ap.add_argument(
        "--pin",
        action="store_true",
        help="experiment: plant + controller on CPU 0, GP + recorder on CPU 1",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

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
            if a.gp_refit_mode:
                s["gp_estimator"]["refit_mode"] = a.gp_refit_mode
            for kv in a.gp:
                key, _, value = kv.partition("=")
                s["gp_estimator"][key] = yaml.safe_load(value)
        opt = RosOptions(
            domain_id=a.domain_id,
            clock_every_steps=a.clock_every,
            truth_every_steps=a.truth_every,
            progress=True,
        )

        def pin(procs):
            if not a.pin:
                return
            for r in procs.procs:
                os.sched_setaffinity(r.pid, {1} if r.launch.name.endswith("gp_estimator") else {0})
            os.sched_setaffinity(0, {1})

        res = run_ros(sc, path, a.controller, 0, settings, opt, on_started=pin)
    plant = res.ros.get("plant", {})
    if not plant:
        print(f"run {res.status}: {res.message}", file=sys.stderr)
        return 1
    steps = int(plant["steps"])
    wall = float(plant["wall_time_s"])
    out = {
        "scenario": sc.name,
        "controller": a.controller,
        "steps": steps,
        "clock_every_steps": a.clock_every,
        "truth_every_steps": a.truth_every,
        "gp_refit_mode": a.gp_refit_mode,
        "status": res.status,
        "wall_per_step_ms": 1e3 * wall / steps,
        "real_time_factor": steps * sc.T_s / wall,
        "plant_round_trip_us": float(plant["timing.round_trip_us"]),
        "plant_step_critical_us": float(plant["timing.step_critical_us"]),
        "plant_advance_us": float(plant["timing.advance_us"]),
        "startup_s": res.timing.get("startup_s"),
    }
    flags = res.ros.get("node_flags", {}).get(sc.dg_names[0], {})
    for key in ("compute_us", "estimate_wait_us"):
        if flags.get(key):
            out[f"controller_{key}"] = flags[key]
    gp = res.ros.get("nodes", {}).get(f"/{sc.dg_names[0]}/gp_estimator", {})
    for key in ("step_us_mean", "step_us_max"):
        if key in gp:
            out[f"gp_{key}"] = float(gp[key])
    if res.record is not None:
        st = res.record.dgs[sc.dg_names[0]]["step_time_us"]
        import numpy as np

        out["controller_core_us_median"] = float(np.median(st))
    out["cpu_us_per_step"] = {
        k: (round(1e6 * v / steps, 1) if v is not None else None) for k, v in res.cpu_s.items()
    }
    print(json.dumps(out, indent=2))
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
