"""lrmpc-launch --commission (apps/orchestrator/commissioning.py): the run's model at the
controller's own filter estimate from a commissioning run, checked against the same two
steps done by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lrmpc_ros.apps.orchestrator import cli
from lrmpc_ros.apps.orchestrator.commissioning import MODEL_KEYS
from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import default_settings
from lrmpc_ros.apps.results.summary import summarize
from plant_sim_node.scenario import load_scenario

DATA = Path(__file__).resolve().parent / "data"


def _inprocess(scenario, seed: int, **lrmpc_settings) -> dict:
    settings = default_settings(scenario.dg_names, "lrmpc")
    settings["dg1"]["lrmpc"].update(lrmpc_settings)
    rec, timing = run_inprocess(scenario, "lrmpc", seed, settings, progress=False)
    return summarize(rec, **timing)


def _launch(tmp_path: Path, *extra: str) -> int:
    return cli.main(
        ["--mode", "inprocess", "--out", str(tmp_path), "--no-figures", "--quiet"] + list(extra)
    )


@pytest.mark.slow
def test_the_run_uses_the_estimate_of_a_commissioning_run(tmp_path):
    """--commission on single-dg-harmonic (seed 0): the commissioning run is lrmpc with its
    filter estimate on and seed 1; the run then has the model at that estimate and is,
    bit for bit, the in-process run with mpc.model_d*_rel set to it by hand."""
    scenario = load_scenario("single-dg-harmonic")
    first = _inprocess(scenario, 1, **{"mpc.lrmpc_filter_estimate": True})
    estimate = first["dgs"]["dg1"]["filter_estimate"]["dR_dL_dC"]
    by_hand = _inprocess(scenario, 0, **dict(zip(MODEL_KEYS, estimate, strict=True)))
    assert _launch(tmp_path, "--scenario", "single-dg-harmonic", "--commission") == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["commissioning"]["dg1"]["dR_dL_dC"] == estimate
    assert s["commissioning"]["dg1"]["seed"] == 1
    # the estimate moved the model (inside the box of the design, dR held at 0)
    dR, dL, dC = estimate
    assert dR == 0.0 and 0.0 < dL <= 0.2 and 0.0 < dC <= 0.1
    for key in ("thd_percent", "v_d_rms_error", "v_q_rms_error", "tube", "w_coverage"):
        assert s["dgs"]["dg1"][key] == by_hand["dgs"]["dg1"][key], key
    nominal = _inprocess(scenario, 0)
    assert s["dgs"]["dg1"]["thd_percent"] != nominal["dgs"]["dg1"]["thd_percent"]


def test_commissioning_refuses_what_it_cannot_do(tmp_path, capsys):
    """pi has no model; a model already moved would be moved twice; a scenario shorter
    than the estimate's period gives no estimate: exit 2, each named."""
    assert _launch(tmp_path, "--controller", "pi", "--commission") == 2
    assert "pi has no model" in capsys.readouterr().err
    moved = tmp_path / "moved.yaml"
    moved.write_text("/**/lrmpc:\n  ros__parameters:\n    mpc:\n      model_dL_rel: 0.1\n")
    shipped = Path(__file__).resolve().parent.parent / "config" / "lrmpc.yaml"
    files = ["--params-file", str(shipped), "--params-file", str(moved)]
    assert _launch(tmp_path, "--commission", *files) == 2
    assert "mpc.model_dL_rel must be 0" in capsys.readouterr().err
    short = str(DATA / "ros-short.yaml")  # 200 steps: the first estimate is at step 200
    assert _launch(tmp_path, "--scenario", short, "--commission") == 2
    assert "no filter estimate for dg1" in capsys.readouterr().err
