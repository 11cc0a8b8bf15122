"""String parameters written for spawned nodes stay strings when rcl reads them.

rcl's params-file parser types an unquoted scalar by its text; PyYAML quotes only what
YAML 1.1 reads as a number. A random run id of hex digits such as ``19533129947011e1``
went out unquoted, came back as a double, and the node refused it at start-up (seen once
in a test run: about 1 in 1000 random ids).
"""

from __future__ import annotations

import pytest
import yaml

from lrmpc_ros.common.params_file import dump_params, write_params_file

AWKWARD = ["19533129947011e1", "1234567890123456", "0e5", "true", "null", "3f9c0a1b"]


def test_every_string_value_is_quoted_and_reads_back():
    text = dump_params({"/dg1/lrmpc": {"ros__parameters": {"run_id": AWKWARD[0], "n": 3}}})
    assert "run_id: '19533129947011e1'" in text and "n: 3" in text
    assert "'ros__parameters'" not in text  # keys stay plain
    assert yaml.safe_load(text)["/dg1/lrmpc"]["ros__parameters"]["run_id"] == AWKWARD[0]


@pytest.mark.ros
@pytest.mark.parametrize("value", AWKWARD)
def test_rcl_reads_them_as_strings(tmp_path, ros_domain, monkeypatch, value):
    from conftest import ROS_AVAILABLE, ROS_SKIP_REASON

    if not ROS_AVAILABLE:
        pytest.skip(ROS_SKIP_REASON)
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from lrmpc_ros.apps.orchestrator.processes import PROFILES_ENV, dds_profile

    monkeypatch.setenv(PROFILES_ENV, str(dds_profile("localhost", tmp_path)))
    path = tmp_path / "params.yaml"
    write_params_file(path, "/probe", {"run_id": value, "names": ["a", value], "x": 1.5})
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain, args=["--ros-args", "--params-file", str(path)])
    try:
        node = Node("probe", context=ctx, automatically_declare_parameters_from_overrides=True)
        run_id = node.get_parameter("run_id")
        assert run_id.type_ == Parameter.Type.STRING and run_id.value == value
        names = node.get_parameter("names")
        assert names.type_ == Parameter.Type.STRING_ARRAY and list(names.value) == ["a", value]
        assert node.get_parameter("x").value == 1.5
        node.destroy_node()
    finally:
        ctx.try_shutdown()
