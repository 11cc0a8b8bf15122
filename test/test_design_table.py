"""Stored robust designs (control/design_table.py): every shipped design is stored, a
stored theta is what the search finds, and only a theta that passes the search's own
acceptance is used."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lrmpc_ros.apps import design_table as rebuild
from lrmpc_ros.apps.orchestrator.settings import default_settings, run_design_table
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control import design_table, robust_design
from lrmpc_ros.control.tube_controller import TubeControllerConfig, ancillary_gain, model_filter
from plant_sim_node.scenario import load_scenario

P = DGParameters()
CFG = TubeControllerConfig()


@pytest.fixture
def fresh_cache():
    robust_design.clear_design_cache()
    yield
    robust_design.clear_design_cache()


def test_every_shipped_design_is_stored(fresh_cache):
    """Fails when the search, its objective or a shipped setting changed without the
    table being rebuilt (``python -m lrmpc_ros.apps.design_table``)."""
    assert rebuild.missing_designs() == []


def _search():
    """stands for the search's source"""


def _other_search():
    """another"""


def test_the_key_ignores_rounding_and_sees_a_change():
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    key = design_table.problem_key([A], [0.95], [_search])
    assert design_table.problem_key([A * (1 + 1e-15)], [0.95 * (1 + 1e-15)], [_search]) == key
    assert design_table.problem_key([A * (1 + 1e-6)], [0.95], [_search]) != key
    assert design_table.problem_key([A], [0.96], [_search]) != key
    assert design_table.problem_key([A], [None], [_search]) != key
    assert design_table.problem_key([A], [0.95], [_other_search]) != key
    with pytest.raises(ValueError, match="non-finite"):
        design_table.problem_key([A * np.nan], [], [])


def _table_with(path, theta):
    """A copy of the packaged table with every theta replaced."""
    data = json.loads(design_table.DEFAULT_TABLE.read_text())
    for entry in data["entries"].values():
        entry["theta"] = [float(v) for v in theta]
    path.write_text(json.dumps(data))
    return path


def test_a_stored_theta_outside_rho_max_is_not_used(tmp_path, monkeypatch, fresh_cache):
    """K = 0 leaves the lightly damped filter at rho ~ 1: found, rejected, and the design
    would be searched (under stored_only: NotStored). Only lookup is spied on: the
    functions of the search are part of the key, a patched one would change it."""
    monkeypatch.setenv(design_table.TABLE_ENV, str(_table_with(tmp_path / "t.json", [0.0] * 6)))
    found = []
    lookup = design_table.lookup
    monkeypatch.setattr(design_table, "lookup", lambda key: found.append(lookup(key)) or found[-1])
    with design_table.stored_only(), pytest.raises(design_table.NotStored):
        ancillary_gain(P, CFG)
    assert len(found) == 1 and found[0] is not None and not found[0].any()
    # the packaged table's theta for the same design is accepted
    monkeypatch.delenv(design_table.TABLE_ENV)
    with design_table.stored_only():
        gain = ancillary_gain(P, CFG)
    assert gain.evaluations == 0 and gain.worst_rho <= CFG.ancillary_rho_max + 1e-3


def test_off_and_a_bad_table_are_named(tmp_path, monkeypatch, fresh_cache):
    monkeypatch.setenv(design_table.TABLE_ENV, "off")
    assert design_table.table_path() is None
    assert design_table.lookup("0" * 64) is None
    monkeypatch.setenv(design_table.TABLE_ENV, str(tmp_path / "none.json"))
    with pytest.raises(FileNotFoundError, match="none.json"):
        design_table.lookup("0" * 64)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": 1, "entries": {"k": {"theta": [1, "x"]}}}))
    monkeypatch.setenv(design_table.TABLE_ENV, str(bad))
    with pytest.raises(ValueError, match=r"bad\.json.*theta"):
        design_table.lookup("k")


@pytest.mark.slow
def test_the_stored_design_is_what_the_search_finds(monkeypatch, fresh_cache):
    """The nominal Table I DG: the stored K against a fresh search on this machine. On
    the table's platform bit for bit; on another (the search's path forks on the last
    bits, docs/robustness.md) the same objective to 1 % and rho_max held."""
    stored = ancillary_gain(P, CFG)
    assert stored.evaluations == 0  # from the table
    monkeypatch.setenv(design_table.TABLE_ENV, "off")
    robust_design.clear_design_cache()
    searched = ancillary_gain(P, CFG)
    assert searched.evaluations > 0
    table = json.loads(design_table.DEFAULT_TABLE.read_text())
    if table["platform"] == design_table.platform_fingerprint():
        np.testing.assert_array_equal(stored.theta, searched.theta)
        np.testing.assert_array_equal(stored.K, searched.K)
    cost = stored.support + stored.extra
    assert cost == pytest.approx(searched.support + searched.extra, rel=0.01)
    assert stored.worst_rho <= CFG.ancillary_rho_max + 1e-3


def test_a_run_searches_a_new_design_once_for_its_nodes(tmp_path, monkeypatch, fresh_cache):
    """run_design_table (ROS mode, before the node processes start): a DG whose model is
    moved (mpc.model_dL_rel) is not in the table; it is searched here and written, with
    every packaged entry, into the run's table, from which a node then takes it without a
    search (stored_only) and with the same K. The shipped setting adds nothing, also
    after another setting's search in the same process."""
    scenario = load_scenario("single-dg-harmonic")
    shipped = default_settings(scenario.dg_names, "lrmpc")
    assert run_design_table(scenario, "lrmpc", shipped, tmp_path) is None
    assert run_design_table(scenario, "pi", shipped, tmp_path) is None
    moved = default_settings(scenario.dg_names, "lrmpc")
    moved["dg1"]["lrmpc"]["mpc.model_dL_rel"] = 0.05
    path = run_design_table(scenario, "lrmpc", moved, tmp_path)
    assert path == tmp_path / "robust_gains.json"
    table = json.loads(path.read_text())["entries"]
    packaged = json.loads(design_table.DEFAULT_TABLE.read_text())["entries"]
    assert set(packaged) < set(table) and len(table) == len(packaged) + 1
    # a design this process searched for another run is not this run's to add
    assert run_design_table(scenario, "lrmpc", shipped, tmp_path / "shipped") is None
    cfg = TubeControllerConfig.from_settings(moved["dg1"]["lrmpc"])
    p = model_filter(scenario.dgs["dg1"].nominal, cfg)
    searched = ancillary_gain(p, cfg)
    robust_design.clear_design_cache()
    monkeypatch.setenv(design_table.TABLE_ENV, str(path))
    with design_table.stored_only():
        node = ancillary_gain(p, cfg)
    assert node.evaluations == 0
    np.testing.assert_array_equal(node.K, searched.K)
