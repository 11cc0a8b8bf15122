"""lrmpc-launch refuses what it can refuse before anything runs (exit code 2, in both
modes, naming what is wrong), warns of loads beyond the DGs' rating, and an interrupted
in-process run still leaves summary.json."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
import yaml
from conftest import with_duration

from lrmpc_ros.apps.orchestrator import cli
from lrmpc_ros.apps.orchestrator.settings import check_settings, default_settings, load_warnings
from lrmpc_ros.common.config_paths import scenario_path
from plant_sim_node.scenario import load_scenario


def _main(capsys, *args) -> tuple[int, str]:
    rc = cli.main([*args, "--no-figures", "--quiet"])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("mode", ["inprocess", "ros"])
def test_an_unwritable_out_fails_before_the_run(data_dir, tmp_path, capsys, ros_domain, mode):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = blocker / "out"  # cannot be a directory, not even for root
    t0 = time.monotonic()
    rc, err = _main(
        capsys,
        "--mode",
        mode,
        "--scenario",
        str(data_dir / "ros-short.yaml"),
        "--out",
        str(out),
        "--domain-id",
        "209",
    )
    assert rc == 2 and f"--out {out}: cannot write there" in err, err
    assert "started" not in err and time.monotonic() - t0 < 10


def test_a_string_for_a_number_is_named_with_its_node_and_key(tmp_path):
    settings = default_settings(["dg1"], "lrmpc")
    check_settings(settings, "lrmpc")  # the shipped ones pass
    for node, key, value, error in [
        (
            "lrmpc",
            "mpc.q_v",
            "heavy",
            "/dg1/lrmpc: parameter 'mpc.q_v' must be a number, got 'heavy'",
        ),
        ("lrmpc", "mpc.horizon", 2.5, "/dg1/lrmpc: parameter 'mpc.horizon' must be an integer"),
        ("lrmpc", "mpc.cost", 3, "/dg1/lrmpc: parameter 'mpc.cost' must be a string"),
        ("lrmpc", "mpc.no_such", 1.0, "/dg1/lrmpc: unknown parameter 'mpc.no_such'"),
        ("lrmpc", "mpc.r_u", 0.0, "/dg1/lrmpc: mpc.r_u must be > 0"),
        ("gp_estimator", "window", "heavy", "/dg1/gp_estimator: window must be an integer"),
    ]:
        bad = {"dg1": {n: dict(v) for n, v in settings["dg1"].items()}}
        bad["dg1"][node][key] = value
        with pytest.raises(ValueError, match=error.replace("(", r"\(").replace(".", r"\.")):
            check_settings(bad, "lrmpc")
    pi = default_settings(["dg1"], "pi")
    pi["dg1"]["lrmpc"]["pi.f_current_hz"] = "fast"
    with pytest.raises(
        ValueError, match=r"/dg1/lrmpc: parameter 'pi\.f_current_hz' must be a number"
    ):
        check_settings(pi, "pi")


def _scenario_with_load(tmp_path, data_dir, S: float):
    text = (data_dir / "ros-short.yaml").read_text().replace("S: 340.0e+3", f"S: {S!r}")
    path = tmp_path / "big-load.yaml"
    path.write_text(text.replace("name: ros-short", "name: big-load"))
    return path


def test_a_load_beyond_the_dgs_rating_is_named(tmp_path, data_dir, capsys):
    """A 100 MVA load on a 3 MVA DG ran without a word (596 violations, status ok)."""
    sc = load_scenario(_scenario_with_load(tmp_path, data_dir, 100e6))
    assert load_warnings(sc) == ["load 'z1' (100 MVA) exceeds the rating of dg1 (3 MVA)"]
    assert load_warnings(load_scenario("single-dg-cpl")) == []
    assert load_warnings(load_scenario("four-dg-droop")) == []
    rc, err = _main(
        capsys,
        "--mode",
        "inprocess",
        "--scenario",
        str(_scenario_with_load(tmp_path, data_dir, 100e6)),
        "--out",
        str(tmp_path / "out"),
    )
    assert "warning: load 'z1' (100 MVA) exceeds the rating of dg1" in err
    # the run itself is not healthy: degraded (3) or unstable (4), never ok
    assert rc in (3, 4)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] != "ok" and s["status_reasons"]


@pytest.mark.slow
def test_sigterm_ends_an_inprocess_run_with_an_interrupted_summary(tmp_path):
    out = tmp_path / "out"
    # 4 s of simulated time: tens of seconds of wall time, whatever the machine's load
    scenario = with_duration(scenario_path("table2-5-7-11-thd30.83"), 4.0, tmp_path)
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lrmpc_ros.apps.orchestrator.cli",
            "--mode",
            "inprocess",
            "--scenario",
            str(scenario),
            "--controller",
            "lrmpc",
            "--out",
            str(out),
            "--no-figures",
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(4.0)  # within the run
        assert p.poll() is None
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 143, p.stderr.read()
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and "SIGTERM" in s["failure"]["message"]


def test_a_plant_outside_the_design_box_is_named(tmp_path, data_dir, capsys):
    """The run goes on (exit 0 here: a short, unloaded scenario) with a warning that names
    the DG, its plant and the box."""
    text = (data_dir / "ros-short.yaml").read_text()
    raw = yaml.safe_load(text)
    raw["dgs"]["dg1"]["uncertainty"] = {"dR_rel": 0.1, "dL_rel": -0.6, "dC_rel": 0.1}
    path = tmp_path / "outside.yaml"
    path.write_text(yaml.safe_dump(raw))
    rc, err = _main(
        capsys, "--mode", "inprocess", "--scenario", str(path), "--out", str(tmp_path / "o")
    )
    assert "warning: dg1: plant dR/dL/dC = +0.1/-0.6/+0.1 lies outside the design box" in err
    assert "|dL| <= 0.2" in err
    _, err = _main(
        capsys,
        "--mode",
        "inprocess",
        "--scenario",
        str(data_dir / "ros-short.yaml"),
        "--out",
        str(tmp_path / "in"),
    )
    assert "design box" not in err
