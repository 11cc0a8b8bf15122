"""Scenario files: the shipped ones load, and validation errors name the key and the file."""

import math

import pytest
import yaml

from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.timegrid import cycles_per_exact_window
from plant_sim_node.scenario import (
    ConstantImpedanceSpec,
    ConstantPowerSpec,
    HarmonicSpec,
    load_scenario,
    parse_scenario,
)

# single-DG scenarios (the multi-DG network ones are checked in test_multi_dg_network.py)
SHIPPED = sorted(
    p.stem
    for p in (config_dir() / "scenarios").glob("*.yaml")
    if "network" not in (yaml.safe_load(p.read_text()) or {})
)
TABLE2 = {
    "table2-5-7-11-thd30.83": ((5, 7, 11), 30.83),
    "table2-5-7-11-thd41.69": ((5, 7, 11), 41.69),
    "table2-5-7-11-thd51.39": ((5, 7, 11), 51.39),
    "table2-5-11-13-thd31.49": ((5, 11, 13), 31.49),
    "table2-5-11-13-thd44.62": ((5, 11, 13), 44.62),
    "table2-5-11-13-thd52.71": ((5, 11, 13), 52.71),
    "table3-5-7-11-thd38": ((5, 7, 11), 38.0),
    "single-dg-harmonic": ((5, 7), 38.0),
    "single-dg-cpl": ((5, 7), 38.0),
}


def test_all_paper_scenarios_are_shipped():
    assert set(TABLE2) <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.dg_names == ("dg1",)
    assert sc.n_steps == round(sc.duration / 250e-6)
    t0, t1 = sc.thd_window
    cycles = (t1 - t0) * sc.f_0
    assert abs(cycles - round(cycles)) < 1e-9 and round(cycles) >= 3
    assert t0 >= max(sc.event_times()) + 0.02  # measured after the last transient settled
    d = sc.dgs["dg1"]
    assert d.nominal.L_f == 100e-6 and d.v_ref == pytest.approx((d.nominal.v_peak, 0.0))
    assert (d.uncertainty.dR_rel, d.uncertainty.dL_rel, d.uncertainty.dC_rel) == (0.1, 0.2, 0.1)


@pytest.mark.parametrize("name", sorted(TABLE2))
def test_paper_cases(name):
    sc = load_scenario(name)
    z = [ld for ld in sc.loads if isinstance(ld, ConstantImpedanceSpec)]
    h = [ld for ld in sc.loads if isinstance(ld, HarmonicSpec)]
    assert len(z) == 1 and z[0].S == 340e3 and z[0].pf == 0.9 and z[0].t_on == 0.05
    assert len(h) == 1 and (h[0].orders, h[0].thd) == TABLE2[name] and h[0].t_on == 0.07
    c = [ld for ld in sc.loads if isinstance(ld, ConstantPowerSpec)]
    if name == "single-dg-cpl":
        assert len(c) == 1 and c[0].P == 500e3 and c[0].Q == 0.0 and c[0].t_on == 0.07
    else:
        assert not c


def test_load_by_path(tmp_path):
    src = config_dir() / "scenarios" / "single-dg-harmonic.yaml"
    p = tmp_path / "mine.yaml"
    p.write_text(src.read_text())
    assert load_scenario(str(p)).name == "single-dg-harmonic"
    with pytest.raises(FileNotFoundError, match="known scenarios"):
        load_scenario("no-such-scenario")


BASE = {
    "name": "x",
    "duration": 0.1,
    "dgs": {"dg1": {}},
    "loads": [{"name": "z1", "type": "constant_impedance", "bus": "dg1", "t_on": 0.01, "S": 1e5}],
}


def _with(path, value):
    d = yaml.safe_load(yaml.safe_dump(BASE))
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    if value is KeyError:
        del cur[path[-1]]
    else:
        cur[path[-1]] = value
    return d


@pytest.mark.parametrize(
    "path, value, key",
    [
        (("bogus",), 1, "bogus"),
        (("duration",), KeyError, "duration"),
        (("duration",), -1, "duration"),
        (("duration",), 0.10001, "duration"),
        (("dgs", "dg1", "parameters"), {"L_x": 1}, "dgs.dg1.parameters.L_x"),
        (("dgs", "dg1", "parameters"), {"L_f": "abc"}, "dgs.dg1.parameters.L_f"),
        (("dgs", "dg1", "uncertainty"), {"dL_rel": 1.5}, "dgs.dg1.uncertainty.dL_rel"),
        (("dgs", "dg1", "uncertainty"), {"dX": 0.1}, "dgs.dg1.uncertainty.dX"),
        (("dgs", "dg1", "reference"), {"v_x": 1}, "dgs.dg1.reference.v_x"),
        (("dgs", "dg1", "initial_state"), "hot", "dgs.dg1.initial_state"),
        (("dgs", "dg1", "limits"), {"v_d": [2, 1]}, "dgs.dg1.limits.v_d"),
        (("loads", 0, "type"), "weird", "loads[0].type"),
        (("loads", 0, "color"), "red", "loads[0].color"),
        (("loads", 0, "S"), KeyError, "loads[0].S"),
        (("loads", 0, "pf"), 1.2, "loads[0].pf"),
        (("loads", 0, "bus"), "pcc", "loads[0].bus"),
        (("loads", 0, "t_on"), 0.5, "loads[0].t_on"),
        (("loads", 0, "t_off"), 0.005, "loads[0].t_off"),
        (("loads", 0, "topology"), "delta", "loads[0].topology"),
        (("measurement_noise",), {"variance": 0.01, "unit": "mV"}, "measurement_noise.unit"),
        (("measurement_noise",), {"sigma": 0.1}, "measurement_noise.sigma"),
        (("metrics",), {"thd_window": [0.05, 0.0625]}, "metrics.thd_window"),
        (("metrics",), {"thd_window": [0.05, 0.2]}, "metrics.thd_window"),
        (("metrics",), {"thd_max_order": 1}, "metrics.thd_max_order"),
        (("metrics",), {"window": 1}, "metrics.window"),
        (("simulation",), {"substeps": 0}, "simulation.substeps"),
    ],
)
def test_validation_error_names_key_and_file(path, value, key):
    with pytest.raises(ValueError) as e:
        parse_scenario(_with(path, value), source="some/file.yaml")
    msg = str(e.value)
    assert msg.startswith("some/file.yaml: ") and key in msg, msg


@pytest.mark.parametrize(
    "load, key",
    [
        ({"type": "harmonic", "orders": [5, 9]}, "loads[0].orders[1]"),
        ({"type": "harmonic", "orders": [4]}, "loads[0].orders[0]"),
        ({"type": "harmonic", "orders": [5, 5]}, "loads[0].orders"),
        ({"type": "harmonic", "thd": -3}, "loads[0].thd"),
        ({"type": "harmonic", "distribution": [1.0]}, "loads[0].distribution"),
        ({"type": "harmonic", "phases": "random"}, "loads[0].phases"),
        ({"type": "harmonic", "fundamental": "power"}, "loads[0].fundamental"),
        ({"type": "constant_power"}, "loads[0].P"),
        ({"type": "constant_power", "P": 1e5, "S": 1e5}, "loads[0].S"),
        ({"type": "constant_power", "P": 1e5, "tau": 0}, "loads[0].tau"),
        ({"type": "constant_power", "P": 1e5, "v_min_pu": 2}, "loads[0].v_min_pu"),
    ],
)
def test_load_type_validation(load, key):
    d = dict(BASE, loads=[{"name": "l", "bus": "dg1", "t_on": 0.01, **load}])
    with pytest.raises(ValueError, match="f.yaml") as e:
        parse_scenario(d, source="f.yaml")
    assert key in str(e.value), str(e.value)


def test_bad_file_is_reported_with_its_path(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: [unclosed\n")
    with pytest.raises(ValueError, match="bad.yaml"):
        load_scenario(str(p))
    p.write_text(yaml.safe_dump(_with(("loads", 0, "zzz"), 1)))
    with pytest.raises(ValueError, match=r"bad\.yaml: loads\[0\]\.zzz"):
        load_scenario(str(p))


def test_defaults_and_alternatives():
    d = dict(
        BASE,
        loads=[
            {
                "name": "c",
                "type": "constant_power",
                "bus": "dg1",
                "t_on": 0.01,
                "S": 1e5,
                "pf": 0.8,
            },
            {
                "name": "h",
                "type": "harmonic",
                "bus": "dg1",
                "t_on": 0.02,
                "orders": [7, 5],
                "distribution": [1.0, 2.0],
                "phases": [10.0, 20.0],
            },
        ],
        dgs={"dg1": {"uncertainty": None}},
    )
    sc = parse_scenario(d)
    c, h = sc.loads
    assert (c.P, c.Q) == pytest.approx((8e4, 6e4)) and c.tau == 1e-3 and c.v_min_pu == 0.5
    # weights and phases follow their orders after sorting
    assert h.orders == (5, 7) and h.distribution == (2.0, 1.0) and h.phases == (20.0, 10.0)
    assert h.S1 == 100e3 and h.fundamental == "current"
    u = sc.dgs["dg1"].uncertainty
    assert (u.dR_rel, u.dL_rel, u.dC_rel) == (0.0, 0.0, 0.0)
    assert sc.measurement_noise.variance == 0.01 and sc.measurement_noise.unit == "SI"
    # 'auto' THD window: after the last event + settle time, a multiple of 3 cycles, to the end
    t0, t1 = sc.thd_window
    assert t1 == pytest.approx(0.1) and t0 >= 0.02 + 0.03
    assert (t1 - t0) * 60 == pytest.approx(3.0)
    assert cycles_per_exact_window(60.0, 40_000.0) == 3
    assert cycles_per_exact_window(50.0, 40_000.0) == 1
    short = parse_scenario(dict(BASE, duration=0.06))
    with pytest.raises(ValueError, match="auto"):
        _ = short.thd_window
    assert math.isclose(sc.h_fine, 25e-6)
