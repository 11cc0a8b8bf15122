"""lrmpc-launch --mode ros on a network scenario: per DG droop -> lrmpc -> plant (frequency
in the command), the same numbers as the in-process run with its droop stage, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lrmpc_ros.control.record_row import TIMING_FIELDS

pytest.importorskip("rclpy", reason="rclpy (ROS 2) not importable: ROS droop tests skipped")

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess  # noqa: E402
from lrmpc_ros.apps.orchestrator.planning import RosOptions  # noqa: E402
from lrmpc_ros.apps.orchestrator.ros_mode import run_ros  # noqa: E402
from lrmpc_ros.apps.orchestrator.settings import default_settings  # noqa: E402
from lrmpc_ros.apps.results.summary import summarize  # noqa: E402
from plant_sim_node.scenario import load_scenario  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def assert_records_equal(rec, ref) -> None:
    assert sorted(rec.dgs) == sorted(ref.dgs)
    for dg in ref.dgs:
        assert sorted(rec.dgs[dg]) == sorted(ref.dgs[dg]), dg
        for key, x in ref.dgs[dg].items():
            if key in TIMING_FIELDS:  # wall time
                continue
            y = rec.dgs[dg][key]
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), (dg, key)
    assert sorted(rec.fine) == sorted(ref.fine)
    for key, x in ref.fine.items():
        assert np.array_equal(x, rec.fine[key]), key
    assert rec.events == ref.events
    for key in ("droop", "network"):
        assert rec.meta[key] == ref.meta[key], key


@pytest.mark.parametrize("controller", ["mpc", "lrmpc"])
def test_ros_two_dg_droop_equals_inprocess(data_dir, ros_domain, controller):
    path = data_dir / "ros-two-dg-droop.yaml"
    sc = load_scenario(path)
    settings = default_settings(sc.dg_names, controller)
    ref, _ = run_inprocess(sc, controller, 1, settings, progress=False)
    res = run_ros(
        sc, str(path), controller, 1, settings, RosOptions(domain_id=ros_domain, progress=False)
    )
    assert res.status == "ok", res.message
    assert_records_equal(res.record, ref)
    per_dg = ("droop", "gp_estimator", "lrmpc") if controller == "lrmpc" else ("droop", "lrmpc")
    nodes = ["/plant_sim"] + [f"/{dg}/{n}" for dg in sc.dg_names for n in per_dg]
    assert res.exit_codes == dict.fromkeys(nodes, 0)  # the GP only for lrmpc, as in-process
    for dg in sc.dg_names:
        assert res.ros["node_flags"][dg]["estimate_timeout"] == 0
    s_ros, s_ref = summarize(res.record), summarize(ref)
    assert s_ros["sharing"] == s_ref["sharing"]
    assert s_ros["network"] == s_ref["network"]
    assert {dg: d["thd_percent"] for dg, d in s_ros["dgs"].items()} == {
        dg: d["thd_percent"] for dg, d in s_ref["dgs"].items()
    }
    assert res.tmp_dir and not Path(res.tmp_dir).exists()
