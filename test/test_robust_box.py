"""Every controller at the nominal plant and at the 8 vertices of the uncertainty box
(|dR| <= 10 %, |dL| <= 20 %, |dC| <= 10 %), in-process, on single-dg-harmonic and
single-dg-cpl: stable, THD < 5 %, no step outside X, status ok, w_coverage reported
(issue 14, "Done when"). And the two-DG droop scenario with the box applied per DG.

All four hold everywhere (mpc, rmpc, lrmpc: the robust design of docs/robustness.md; pi:
control/pi_design.py, section "The PI baseline"). 72 + 2 runs: slow.
"""

from __future__ import annotations

import copy

import pytest
import yaml

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common.config_paths import config_dir
from plant_sim_node.scenario import parse_scenario

pytestmark = pytest.mark.slow

PLANTS = [(0.0, 0.0, 0.0)] + [
    (sR * 0.1, sL * 0.2, sC * 0.1) for sR in (-1, 1) for sL in (-1, 1) for sC in (-1, 1)
]
CONTROLLERS = ("pi", "mpc", "rmpc", "lrmpc")


def _scenario(name: str, unc):
    d = copy.deepcopy(yaml.safe_load((config_dir() / "scenarios" / f"{name}.yaml").read_text()))
    for dg in d["dgs"].values():
        dg["uncertainty"] = dict(zip(("dR_rel", "dL_rel", "dC_rel"), unc, strict=True))
    return parse_scenario(d, source=f"{name} at {unc}")


@pytest.mark.parametrize("unc", PLANTS, ids=lambda u: "/".join(f"{v:+.1f}" for v in u))
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("scenario", ["single-dg-harmonic", "single-dg-cpl"])
def test_controller_holds_on_the_box(scenario, controller, unc):
    rec, timing = run_inprocess(_scenario(scenario, unc), controller, 0, progress=False)
    s = summarize(rec, **timing)
    d = s["dgs"]["dg1"]
    assert s["status"] == "ok", s["status_reasons"]
    assert d["constraint_violations"] == 0
    assert d["thd_percent"] < 5.0
    if controller != "pi":  # reported; lrmpc's learned W-hat is no worst case (94.6 % seen)
        assert d["w_coverage"] is not None and 0.9 < d["w_coverage"] <= 1.0


@pytest.mark.parametrize("unc", [(0.1, 0.2, 0.1), (0.1, -0.2, 0.1)], ids=["+20%L", "-20%L"])
def test_two_dg_droop_with_the_box_applied_per_dg(unc):
    """Both DGs at the same vertex, lrmpc: ok at +20 % and at -20 % L_f."""
    rec, timing = run_inprocess(_scenario("two-dg-droop", unc), "lrmpc", 0, progress=False)
    s = summarize(rec, **timing)
    assert s["status"] == "ok", s["status_reasons"]
    for d in s["dgs"].values():
        assert d["constraint_violations"] == 0 and d["thd_percent"] < 5.0
