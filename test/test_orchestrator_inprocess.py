"""lrmpc-launch --mode inprocess: outputs, summary schema, errors; params-file reading."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator import cli
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.common.params_file import node_parameters

DATA = Path(__file__).parent / "data"
REQUIRED_TOP = {
    "scenario",
    "controller",
    "mode",
    "status",
    "seed",
    "sim_time_s",
    "wall_time_s",
    "startup_s",
    "steps",
    "dgs",
}
REQUIRED_DG = {
    "thd_percent",
    "thd_window_s",
    "v_d_rms_error",
    "v_q_rms_error",
    "constraint_violations",
    "fallbacks",
    "missed_steps",
    "step_time_us",
    "tube",
}


def test_inprocess_run_writes_summary_report_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(
        [
            "--mode",
            "inprocess",
            "--scenario",
            str(DATA / "single-dg-rl-only.yaml"),
            "--controller",
            "rmpc",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert REQUIRED_TOP <= set(s)
    assert s["status"] == "ok" and s["mode"] == "inprocess" and s["controller"] == "rmpc"
    assert s["steps"] == 400 and s["sim_time_s"] == pytest.approx(0.1)
    d = s["dgs"]["dg1"]
    assert REQUIRED_DG <= set(d)
    assert set(d["step_time_us"]) == {"median", "p99", "max"}
    assert {"v_d", "v_q", "i_fd", "i_fq", "u"} <= set(d["tube"])
    assert 0 < d["thd_percent"] < 5
    report = (out / "report.md").read_text()
    assert "rmpc" in report and "THD" in report
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert {
        "dg1_v_dq.png",
        "dg1_v_abc.png",
        "dg1_load_current_gp.png",
        "dg1_control_input.png",
        "dg1_tube_margins.png",
    } <= set(pngs)
    printed = capsys.readouterr().out
    assert "THD" in printed and "results in" in printed
    # the saved record reproduces the summary's THD
    rec = RunRecord.load(out / "run.npz")
    from lrmpc_ros.apps.results.summary import summarize

    assert summarize(rec)["dgs"]["dg1"]["thd_percent"] == pytest.approx(d["thd_percent"], rel=1e-12)


def test_unknown_scenario_is_a_clear_error(tmp_path, capsys):
    rc = cli.main(["--mode", "inprocess", "--scenario", "no-such-scenario", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "no-such-scenario" in err and "known scenarios" in err


def test_bad_parameter_in_params_file_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**/lrmpc:\n  ros__parameters:\n    mpc:\n      horizon: 0\n")
    rc = cli.main(
        [
            "--mode",
            "inprocess",
            "--scenario",
            str(DATA / "single-dg-rl-only.yaml"),
            "--controller",
            "mpc",
            "--params-file",
            str(bad),
            "--out",
            str(tmp_path / "o"),
            "--quiet",
            "--no-figures",
        ]
    )
    assert rc == 2
    assert "mpc.horizon" in capsys.readouterr().err


def test_params_file_matching_and_flattening(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(
        "/**:\n  ros__parameters: {use_sim_time: true, a: 1}\n"
        "/**/lrmpc:\n  ros__parameters: {a: 2, mpc: {horizon: 7}}\n"
        "/dg2/lrmpc:\n  ros__parameters: {a: 3}\n"
        "other:\n  ros__parameters: {a: 4}\n"
    )
    p1 = node_parameters(f, "lrmpc", "/dg1")
    assert p1 == {"use_sim_time": True, "a": 2, "mpc.horizon": 7}
    assert node_parameters(f, "lrmpc", "/dg2")["a"] == 3
    assert node_parameters(f, "gp_estimator", "/dg1") == {"use_sim_time": True, "a": 1}
    f.write_text("lrmpc: {no_params: 1}\n")
    with pytest.raises(ValueError, match="ros__parameters"):
        node_parameters(f, "lrmpc", "/dg1")


def test_inprocess_runs_are_deterministic():
    from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
    from plant_sim_node.scenario import load_scenario

    sc = load_scenario(DATA / "single-dg-rl-only.yaml")
    a, _ = run_inprocess(sc, "lrmpc", 3, None, progress=False)
    b, _ = run_inprocess(sc, "lrmpc", 3, None, progress=False)
    for key in ("u", "x_meas", "gp_mean", "margin.v_d"):
        np.testing.assert_array_equal(a.dgs["dg1"][key], b.dgs["dg1"][key])
