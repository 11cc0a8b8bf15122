"""Closed loop, in process: droop -> reference and frequency -> controller -> network plant.

Controller: ``mpc`` (the nominal MPC of lrmpc_ros.control). The PI controller is not used:
on a network (a line and a bus capacitor behind the filter, even a single DG) its
delay-compensated loops are unstable without any droop (docs/multi_dg.md).
"""

import json
import math

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.apps.results.writer import droop_figures, write_report
from plant_sim_node.scenario import load_scenario

CONTROLLER = "mpc"


def _run(name):
    sc = load_scenario(name)
    rec, timing = run_inprocess(sc, CONTROLLER, 0, None, progress=False)
    return sc, rec, summarize(rec, **timing)


@pytest.fixture(scope="module")
def two():
    return _run("two-dg-droop")


@pytest.fixture(scope="module")
def four():
    return _run("four-dg-droop")


def test_two_dg_active_power_sharing_and_droop_line(two):
    sc, rec, s = two
    sh = s["sharing"]
    assert sh["p_ratio_expected"] == pytest.approx(0.9 / 0.6)
    assert sh["q_ratio_expected"] == pytest.approx(0.87 / 0.5)
    assert sh["p_ratio"] == pytest.approx(sh["p_ratio_expected"], rel=0.02)  # measured: 0.01 %
    assert sh["window_s"] == pytest.approx([0.9, 1.2])
    f = {g: v["f_hz"] for g, v in sh["per_dg"].items()}
    for g, v in sh["per_dg"].items():
        # on the droop line f = f_n - m P (P the true mean power of the window) ...
        assert abs(v["f_minus_droop_line_hz"]) < 2e-3, g
        # ... and the load shared: 340 kVA / 0.9 (at the bus voltage) + 500 kW CPL
    assert abs(f["dg1"] - f["dg2"]) < 1e-3
    p_tot = sum(v["p_w"] for v in sh["per_dg"].values())
    bus = s["network"]["buses"]["pcc"]
    p_load = 306e3 * bus["v_pu"] ** 2 + 500e3
    assert p_tot == pytest.approx(p_load, rel=5e-3)  # + line losses (~1 kW)
    assert 59.6 < f["dg1"] < 59.8  # 0.6 Hz/MW * 0.47 MW
    # the load bus follows: same frequency (PLL), voltage within 5 %
    assert bus["f_hz"] == pytest.approx(f["dg1"], abs=1e-3)
    assert 0.95 < bus["v_pu"] < 1.0
    # Q is shared too (ratio 1.51 against n2/n1 = 1.74 on equal lines), both DGs deliver Q
    assert all(v["q_var"] > 0 for v in sh["per_dg"].values())
    assert 1.0 < sh["q_ratio"] < sh["q_ratio_expected"]


def test_two_dg_no_growing_oscillation_and_per_event_powers(two):
    sc, rec, s = two
    t = rec.dgs["dg1"]["t"]
    for g in ("dg1", "dg2"):
        p = rec.dgs[g]["p_true"]
        # ripple (std) over 100 ms windows: decays after each event, does not grow at the end
        stds = [np.std(p[(t >= a) & (t < a + 0.1)]) for a in (0.8, 0.9, 1.0, 1.1)]
        assert max(stds[1:]) < 1.5 * stds[0] + 1e3
        assert stds[-1] < 0.01 * np.mean(p[t >= 1.1])
        assert np.all(np.isfinite(rec.dgs[g]["x_true"]))
    assert s["dgs"]["dg1"]["constraint_violations"] == 0
    ev = s["power_after_events"]["dg1"]
    assert [e["after"].split()[0] for e in ev] == ["start", "z1", "cpl1"]
    for a, b in zip(ev, s["power_after_events"]["dg2"], strict=True):
        if a["after"] != "start":  # each event's settled state is shared 1.5 : 1
            assert a["p_w"] / b["p_w"] == pytest.approx(1.5, rel=0.02)
            assert a["f_hz"] == pytest.approx(b["f_hz"], abs=1e-3)
    assert ev[0]["p_w"] == pytest.approx(0.0, abs=3e3)  # no load: no power, f = f_n
    assert ev[0]["f_hz"] == pytest.approx(60.0, abs=2e-3)
    assert ev[1]["p_w"] < ev[2]["p_w"]
    # THD at the droop frequency (no harmonic load here): clean sines
    for g in ("dg1", "dg2"):
        assert s["dgs"][g]["thd_percent"] < 0.1
        assert s["dgs"][g]["thd_fundamental_hz"] == pytest.approx(s["sharing"]["per_dg"][g]["f_hz"])
    json.dumps(s, allow_nan=False)  # summary.json is valid JSON


def test_four_dg_sharing_and_thd(four):
    sc, rec, s = four
    sh = s["sharing"]
    exp = [0.9 / 0.6, 0.75 / 0.6, 1.2 / 0.6]
    assert sh["p_ratio_expected"] == pytest.approx(exp)
    assert sh["p_ratio"] == pytest.approx(exp, rel=0.02)  # measured: < 0.1 %
    assert len(sh["q_ratio"]) == 3 and len(sh["q_ratio_expected"]) == 3
    freqs = [v["f_hz"] for v in sh["per_dg"].values()]
    assert max(freqs) - min(freqs) < 1e-3
    for g, v in sh["per_dg"].items():
        assert abs(v["f_minus_droop_line_hz"]) < 2e-3, g
        thd = s["dgs"][g]["thd_percent"]
        assert thd is not None and thd < 5.0, (g, thd)  # measured ~0.8 % (100 kVA 5th/7th load)
        assert thd > 0.2  # the harmonic load is there
    bus = s["network"]["buses"]["pcc"]
    assert bus["thd_percent"] < 5.0 and 0.95 < bus["v_pu"] < 1.0
    assert len(s["power_after_events"]["dg4"]) == 5  # start + 4 events


def test_report_figures_and_table(two, tmp_path):
    sc, rec, s = two
    names = droop_figures(rec, tmp_path)
    assert names == ["droop_powers.png", "load_bus_voltage_frequency.png"]
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)
    text = write_report(rec, s, tmp_path, names).read_text()
    assert "## Power sharing" in text and "expected m2/m1 1.5000" in text


def test_record_contents(two):
    sc, rec, s = two
    d = rec.dgs["dg2"]
    n = len(d["t"])
    for key in ("p", "q", "p_filt", "q_filt", "f_hz", "p_true", "q_true", "delta"):
        assert d[key].shape == (n,), key
    assert rec.fine["bus.pcc.v_mag"].shape == (n,)
    assert rec.fine["bus.pcc.v_abc"].shape == (3, 10 * n)
    # the voltage reference the controller got: droop (v*_q = -R_v i_oq with the virtual R)
    zb = 600.0**2 / 3e6
    rv = rec.meta["droop"]["dg2"]["virtual_resistance_pu"] * zb
    k = n - 1
    assert d["r"][k, 1] == pytest.approx(-rv * d["i_o_meas"][k, 1], abs=1e-9)
    assert d["r"][k, 0] == pytest.approx(
        rec.meta["droop"]["dg2"]["V_n"]
        - rec.meta["droop"]["dg2"]["n_v_per_var"] * d["q_filt"][k]
        - rv * d["i_o_meas"][k, 0],
        abs=1e-9,
    )
    # frequencies drive the plant: delta integrates 2 pi (f - f_0)
    dl = np.unwrap(d["delta"])
    assert dl[-1] - dl[0] == pytest.approx(
        2 * math.pi * np.sum(d["f_hz"][:-1] - 60.0) * sc.T_s, rel=1e-9
    )
