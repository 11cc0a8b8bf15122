"""The GP's sampling period T_s is the DG's, in-process and through the nodes alike.

GPConfig.T_s sets the harmonic kernel's frequencies in cycles per sample
(order * f_0 * T_s): a DG sampled at 100 us must not get a kernel built for 250 us.
"""

from __future__ import annotations

import pytest
import yaml

from lrmpc_ros.apps.orchestrator.ros_mode import RosOptions, plan_nodes
from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.common.config_paths import config_dir
from plant_sim_node.scenario import parse_scenario

T_S = 100e-6  # not GPConfig's default 250 us


@pytest.fixture(scope="module")
def scenario():
    raw = yaml.safe_load((config_dir() / "scenarios" / "single-dg-harmonic.yaml").read_text())
    raw["dgs"]["dg1"]["parameters"] = {"T_s": T_S, "delay": 80e-6}
    return parse_scenario(raw, "single-dg-harmonic at 100 us")


def _harmonic_freqs(f_0: float, T_s: float) -> tuple[float, float]:
    return (6 * f_0 * T_s, 12 * f_0 * T_s)  # the shipped orders (6, 12), cycles per sample


def test_inprocess_stack_gives_the_gp_the_dg_sampling_period(scenario):
    settings = default_settings(scenario.dg_names, "lrmpc")["dg1"]
    assert settings["gp_estimator"]["kernel"] == "harmonic"  # config/gp_estimator.yaml
    est = build_dg_stack("lrmpc", scenario, "dg1", settings).estimator
    try:
        assert est.config.T_s == T_S
        assert est.config.build_kernel().freqs == pytest.approx(_harmonic_freqs(60.0, T_S))
    finally:
        est.close()


def test_ros_plan_gives_the_gp_node_the_dg_sampling_period(scenario):
    settings = default_settings(scenario.dg_names, "lrmpc")
    nodes = plan_nodes(scenario, "single-dg-harmonic", "lrmpc", 0, settings, RosOptions())
    (gp,) = [n for n in nodes if n.name == "/dg1/gp_estimator"]
    assert gp.params["model.T_s"] == T_S and gp.params["kernel"] == "harmonic"


@pytest.mark.ros
def test_gp_node_passes_its_sampling_period_to_the_estimator(ros_context):
    from rclpy.parameter import Parameter

    from lrmpc_ros.nodes.gp_node import GPEstimatorNode

    overrides = [
        Parameter("model.T_s", value=T_S),
        Parameter("model.delay", value=0.5 * T_S),  # the delay must stay below T_s
        Parameter("kernel", value="harmonic"),
    ]
    node = GPEstimatorNode(context=ros_context, namespace="/dg1", parameter_overrides=overrides)
    try:
        cfg = node.estimator.config
        assert node.T_s == T_S and cfg.T_s == T_S and cfg.kernel == "harmonic"
        assert cfg.build_kernel().freqs == pytest.approx(_harmonic_freqs(60.0, T_S))
    finally:
        node.destroy_node()
