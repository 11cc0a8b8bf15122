"""lrmpc-launch --compose: the nodes of a DG (or all) in one process and one executor,
still separate nodes on their topics: the same record as in-process, bit for bit; and
the plant's command latency of every step."""

from __future__ import annotations

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.planning import (
    CONTAINER_MODULE,
    RosOptions,
    group_processes,
    plan_nodes,
)
from lrmpc_ros.apps.orchestrator.settings import default_settings
from lrmpc_ros.control.record_row import TIMING_FIELDS
from plant_sim_node.scenario import load_scenario


def _plan(data_dir, scenario="ros-two-dg", controller="lrmpc"):
    sc = load_scenario(data_dir / f"{scenario}.yaml")
    settings = default_settings(sc.dg_names, controller)
    return plan_nodes(sc, str(data_dir / f"{scenario}.yaml"), controller, 0, settings, RosOptions())


def test_group_processes_per_dg_and_all(data_dir):
    nodes = _plan(data_dir)
    names = [n.name for n in nodes]
    assert group_processes(nodes, "") == nodes
    per_dg = group_processes(nodes, "dg")
    assert [p.name for p in per_dg] == ["/plant_sim", "/dg1/composed", "/dg2/composed"]
    assert [m.name for m in per_dg[1].members] == ["/dg1/gp_estimator", "/dg1/lrmpc"]
    assert per_dg[1].module == CONTAINER_MODULE and per_dg[0].members == ()
    (one,) = group_processes(nodes, "all")
    assert one.name == "/composed" and [m.name for m in one.members] == names
    with pytest.raises(ValueError, match="compose"):
        group_processes(nodes, "some")


def test_container_command_names_each_member_and_one_params_file(data_dir, tmp_path):
    import yaml

    from lrmpc_ros.apps.orchestrator.processes import node_command, write_params_file

    (one,) = group_processes(_plan(data_dir), "all")
    path = write_params_file(tmp_path / "p.yaml", {m.name: m.params for m in one.members})
    cmd = node_command(one, path)
    assert cmd[1:4] == ["-P", "-m", CONTAINER_MODULE]
    assert cmd[4:-3] == [
        "plant_sim@/",
        "gp_estimator@/dg1",
        "lrmpc@/dg1",
        "gp_estimator@/dg2",
        "lrmpc@/dg2",
    ]
    assert cmd[-3:] == ["--ros-args", "--params-file", str(path)]
    sections = yaml.safe_load(path.read_text())
    assert sorted(sections) == sorted(m.name for m in one.members)
    lrmpc = one.members[2]
    assert sections["/dg1/lrmpc"]["ros__parameters"]["controller"] == lrmpc.params["controller"]


def test_container_refuses_malformed_members():
    pytest.importorskip("rclpy")
    from lrmpc_ros.apps.orchestrator.container import parse_members

    assert parse_members(["lrmpc@/dg1", "plant_sim@/"]) == [("lrmpc", "/dg1"), ("plant_sim", "/")]
    for bad in (["lrmpc"], ["lrmpc@dg1"], ["nope@/dg1"], []):
        with pytest.raises(ValueError):
            parse_members(bad)


def test_command_latency_counts_the_first_command_of_each_step():
    pytest.importorskip("rclpy")
    from plant_sim_node.node import CommandLatency

    lat = CommandLatency(("dg1", "dg2"), 3)
    lat.measurement_out("dg1", 0, 10.0)
    lat.command_in("dg1", 0, 10.001)
    lat.command_in("dg1", 0, 10.5)  # a duplicate: the first stays
    lat.command_in("dg1", 7, 11.0)  # not a step of the run
    lat.measurement_out("dg1", 1, 11.0)
    lat.command_in("dg1", 1, 11.003)
    v = lat.done_values()
    assert v["latency.dg1.n"] == "2" and v["latency.dg2.n"] == "0"
    assert float(v["latency.dg1.median_us"]) == pytest.approx(2000.0, abs=0.1)
    assert float(v["latency.dg1.max_us"]) == pytest.approx(3000.0, abs=0.1)
    assert "latency.dg2.median_us" not in v
    # the health report's running figures: the steps before step k (here: 0 only)
    assert lat.recent(1) == {"latency.dg1.median_us": 1000.0, "latency.dg1.p99_us": 1000.0}
    assert lat.recent(0) == {}


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize(
    "scenario, controller, compose",
    [("ros-short", "lrmpc", "all"), ("ros-two-dg", "pi", "dg"), ("ros-two-dg", "lrmpc", "all")],
)
def test_composed_run_equals_inprocess(data_dir, ros_domain, scenario, controller, compose):
    pytest.importorskip("rclpy")
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from lrmpc_ros.apps.orchestrator.ros_mode import run_ros

    path = data_dir / f"{scenario}.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, controller)
    ref, _ = run_inprocess(sc, controller, 1, settings, progress=False)
    opt = RosOptions(domain_id=ros_domain, progress=False, compose=compose)
    res = run_ros(sc, str(path), controller, 1, settings, opt)
    assert res.status == "ok", res.message
    for dg in sc.dg_names:
        for key, x in ref.dgs[dg].items():
            if key in TIMING_FIELDS:
                continue
            y = res.record.dgs[dg][key]
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), (dg, key)
        done = res.ros["plant"]
        assert int(done[f"latency.{dg}.n"]) == sc.n_steps
        med, p99 = float(done[f"latency.{dg}.median_us"]), float(done[f"latency.{dg}.p99_us"])
        assert 0 < med <= p99 <= float(done[f"latency.{dg}.max_us"])
    for key, x in ref.fine.items():
        assert np.array_equal(x, res.record.fine[key]), key
    expected = ["/plant_sim"] if compose == "dg" else []
    expected += [f"/{dg}/composed" for dg in sc.dg_names] if compose == "dg" else ["/composed"]
    assert res.exit_codes == dict.fromkeys(expected, 0)


@pytest.mark.parametrize(
    "argv, compose", [([], ""), (["--compose"], "all"), (["--compose", "dg"], "dg")]
)
def test_compose_option(argv, compose):
    from lrmpc_ros.apps.orchestrator.cli import build_parser
    from lrmpc_ros.apps.orchestrator.ros_cli import options_from_args

    args = build_parser().parse_args(["--quiet", *argv])
    assert options_from_args(args).compose == compose


def test_container_imports_the_installed_package_not_one_in_the_working_directory(
    data_dir, tmp_path
):
    """A launch from inside another source tree: ``python -m`` would import that tree's
    lrmpc_ros for the composed process (while the separate nodes' console scripts import
    the installed one); the container's interpreter flags keep the working directory out."""
    import subprocess

    from lrmpc_ros.apps.orchestrator.processes import node_command

    (one,) = group_processes(_plan(data_dir), "all")
    interpreter = node_command(one, tmp_path / "p.yaml")[:2]
    shadow = tmp_path / "other_checkout" / "lrmpc_ros"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('the working directory was used')\n")
    out = subprocess.run(
        [*interpreter, "-c", "import lrmpc_ros; print(lrmpc_ros.__file__)"],
        cwd=shadow.parent,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert str(shadow.parent) not in out.stdout
