"""The shipped eight-DG droop scenario (the scaling benchmark's largest case), in process
and cut short: every DG regulates its voltage and the active power is shared by the
droop gains (independent reference: f_n - m_i P_i equal for all i, so P_1 / P_i = m_i / m_1)."""

from __future__ import annotations

import pytest
import yaml

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.planning import RosOptions, group_processes, plan_nodes
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common.config_paths import scenario_path
from plant_sim_node.scenario import load_scenario


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """eight-dg-droop to 0.3 s: the 680 kVA load from 100 ms, 150 ms to settle, a 50 ms
    window (three cycles) for THD and sharing."""
    data = yaml.safe_load(scenario_path("eight-dg-droop").read_text())
    data.update(name="eight-dg-droop-short", duration=0.3)
    data["loads"] = [ld for ld in data["loads"] if ld["t_on"] < 0.2]
    data["metrics"]["thd_window"] = [0.25, 0.3]
    path = tmp_path_factory.mktemp("eight") / "eight-dg-droop-short.yaml"
    path.write_text(yaml.safe_dump(data))
    sc = load_scenario(path)
    rec, timing = run_inprocess(sc, "mpc", 0, None, progress=False)
    return sc, summarize(rec, **timing)


def test_the_shipped_scenario_has_eight_dgs_within_their_ratings():
    from lrmpc_ros.apps.orchestrator.settings import load_warnings

    sc = load_scenario("eight-dg-droop")
    assert sc.dg_names == tuple(f"dg{i}" for i in range(1, 9))
    assert load_warnings(sc) == []


def test_eight_dgs_regulate_and_share_active_power_by_their_droop_gains(short_run):
    sc, s = short_run
    assert s["status"] == "ok" and set(s["dgs"]) == set(sc.dg_names)
    for dg, d in s["dgs"].items():
        assert d["thd_percent"] < 5.0, dg
        assert d["fallbacks"] == 0 and d["constraint_violations"] == 0, dg
    m = [sc.dgs[dg].droop["m"] for dg in sc.dg_names]
    sh = s["sharing"]
    assert sh["p_ratio_expected"] == pytest.approx([mi / m[0] for mi in m[1:]])  # P_1 / P_i
    assert sh["p_ratio"] == pytest.approx(sh["p_ratio_expected"], rel=0.02)
    p_total = sum(v["p_w"] for v in sh["per_dg"].values())
    v_pu = s["network"]["buses"]["pcc"]["v_pu"]
    assert p_total == pytest.approx(0.9 * 680e3 * v_pu**2, rel=0.01)  # + line losses


def test_eight_dgs_compose_into_one_process_per_dg(tmp_path):
    sc = load_scenario("eight-dg-droop")
    nodes = plan_nodes(sc, "eight-dg-droop", "lrmpc", 0, {}, RosOptions())
    assert len(nodes) == 1 + 8 * 3  # the plant; droop, gp_estimator, lrmpc per DG
    per_dg = group_processes(nodes, "dg")
    assert len(per_dg) == 9 and all(len(p.members) == 3 for p in per_dg[1:])
