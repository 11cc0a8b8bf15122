"""rmpc's design W_2 and the harmonic loads' ripple (docs/robustness.md "The envelope of
W_2"): K's search has its own envelope (``ancillary_w2_*``), so a wider tube envelope
(config/lrmpc_ripple_envelope.yaml) leaves K, and with it the harmonic rejection, as it
is; with that overlay rmpc's realised disturbance stays inside its design W on the 51 %
row of Table II, where with the shipped envelope it does not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import dg_settings
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.tube_controller import (
    TubeControllerConfig,
    parametric_envelope_bound,
    search_envelope_bound,
)
from plant_sim_node.scenario import load_scenario

P = DGParameters()


def test_the_search_envelope_does_not_follow_the_tube_envelope():
    cfg = TubeControllerConfig()
    shipped = parametric_envelope_bound(P, cfg)
    np.testing.assert_array_equal(search_envelope_bound(P, cfg), shipped)  # the same by default
    wider = replace(cfg, w2_dv_pu=0.10, w2_du_pu=0.06)
    np.testing.assert_array_equal(search_envelope_bound(P, wider), shipped)
    rated = parametric_envelope_bound(P, wider)
    assert (rated[:4] > shipped[:4]).all()
    assert (rated[4:] == 0).all()  # the stored input stays exact
    # the search's own deviations move it, as they move the tube's
    moved = replace(cfg, ancillary_w2_dv_pu=0.10, ancillary_w2_du_pu=0.06)
    np.testing.assert_array_equal(search_envelope_bound(P, moved), rated)
    # a maximum of linear functions over growing boxes: monotone in each width
    assert (parametric_envelope_bound(P, replace(wider, w2_dv_pu=0.2)) >= rated).all()


def _rmpc(files: list[str]) -> dict:
    sc = load_scenario("table2-5-7-11-thd51.39")
    settings = {dg: dg_settings(files, dg, "rmpc") for dg in sc.dg_names}
    rec, timing = run_inprocess(sc, "rmpc", 0, settings, progress=False)
    return summarize(rec, **timing)["dgs"]["dg1"]


@pytest.mark.slow
def test_the_ripple_envelope_makes_rmpc_design_w_cover_the_51_percent_row():
    """table2-5-7-11-thd51.39, rmpc: with the shipped envelope (deviations of 1 % from the
    steady state) the realised w left W on 11 % of the steps (v and u deviate by 5-9 %);
    with the overlay it stays inside (measured 1.000), at the same K and nearly the same
    THD (5.63 -> 5.71 %)."""
    cfg = config_dir()
    shipped = [cfg / "lrmpc.yaml", cfg / "gp_estimator.yaml"]
    ripple = [cfg / "lrmpc.yaml", cfg / "lrmpc_ripple_envelope.yaml", cfg / "gp_estimator.yaml"]
    before, now = _rmpc(shipped), _rmpc(ripple)
    assert before["w_coverage"] < 0.95
    assert now["w_coverage"] >= 0.99
    for d in (before, now):
        assert d["constraint_violations"] == 0 and d["fallbacks"] == 0
    assert now["thd_percent"] <= 1.05 * before["thd_percent"]
    # the same K: the tube grows by what the wider W_2 adds (373 -> 464 V on v_d)
    assert now["tube"]["v_d"]["mean"] > before["tube"]["v_d"]["mean"] + 50.0
