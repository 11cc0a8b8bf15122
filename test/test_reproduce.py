"""lrmpc-reproduce: the job machinery, and the --quick report against independent runs.

The report's numbers must be the runs' numbers: one shipped run and one varied run
(the rating sweep's) are redone here through the public in-process interface, their THD
recomputed from the waveform, and compared with report.md and results.json. The paper's
values are checked against this file's own copy of Tables II-IV.
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml
from conftest import script_command

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.reproduce import robustness
from lrmpc_ros.apps.reproduce.diagnosis import dq_ripple, failure_mode
from lrmpc_ros.apps.reproduce.jobs import Job, build_scenario, canonical
from lrmpc_ros.apps.reproduce.rating import crossing
from lrmpc_ros.apps.reproduce.runs import unique_jobs
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.common import metrics
from lrmpc_ros.common.config_paths import scenario_path
from plant_sim_node.scenario import load_scenario

# The paper's Tables II-IV and Sec. V-A (voltage THD %), copied here from the paper's text
# independently of lrmpc_ros.apps.reproduce.paper_values.
PAPER = {
    ("table2-5-7-11-thd30.83", "lrmpc"): 1.97,
    ("table2-5-7-11-thd30.83", "rmpc"): 2.02,
    ("table2-5-7-11-thd30.83", "mpc"): 3.58,
    ("table2-5-7-11-thd41.69", "lrmpc"): 2.03,
    ("table2-5-7-11-thd41.69", "rmpc"): 2.07,
    ("table2-5-7-11-thd41.69", "mpc"): 3.67,
    ("table2-5-7-11-thd51.39", "lrmpc"): 2.07,
    ("table2-5-7-11-thd51.39", "rmpc"): 2.15,
    ("table2-5-7-11-thd51.39", "mpc"): 3.91,
    ("table2-5-11-13-thd31.49", "lrmpc"): 2.02,
    ("table2-5-11-13-thd31.49", "rmpc"): 2.11,
    ("table2-5-11-13-thd31.49", "mpc"): 3.62,
    ("table2-5-11-13-thd44.62", "lrmpc"): 2.12,
    ("table2-5-11-13-thd44.62", "rmpc"): 2.24,
    ("table2-5-11-13-thd44.62", "mpc"): 3.76,
    ("table2-5-11-13-thd52.71", "lrmpc"): 2.21,
    ("table2-5-11-13-thd52.71", "rmpc"): 2.36,
    ("table2-5-11-13-thd52.71", "mpc"): 4.02,
    ("table3-5-7-11-thd38", "lrmpc"): 2.01,
    ("table3-5-7-11-thd38", "rmpc"): 2.08,
    ("table3-5-7-11-thd38", "mpc"): 3.62,
    ("table3-5-7-11-thd38", "pi"): 3.74,
    ("single-dg-cpl", "lrmpc"): 2.39,
    ("single-dg-cpl", "rmpc"): 2.48,
    ("single-dg-cpl", "pi"): 3.95,
    ("single-dg-harmonic", "lrmpc"): 2.01,
}
SECTIONS = (
    "### Table II:",
    "### Table III:",
    "### Table IV:",
    "### Sec. V-A:",
    "### Tube margins",
    "### Tube margins at a commissioned model",
    "### Tube margins with the model error previewed (opt-in)",
    "## Two-DG droop",
    "## Robustness sweep",
    "## Nonlinear-load rating sweep",
    "## The paper's literal formulation",
    "## What each departure from the paper does",
    "## Issue 11: done when",
)
FIGURES = (
    "dq_voltages.png",
    "thd_bars.png",
    "gp_prediction.png",
    "tube_margins.png",
    "droop_pqf.png",
    "rating_sweep.png",
    "robustness_heatmap.png",
)


# -- the job machinery ------------------------------------------------------------------
def test_a_variation_equal_to_the_shipped_value_is_the_shipped_run():
    shipped = Job("single-dg-harmonic", "lrmpc")
    assert canonical(Job("single-dg-harmonic", "lrmpc", s1_kva=100.0)) == shipped
    assert canonical(Job("single-dg-harmonic", "lrmpc", uncertainty=(0.1, 0.2, 0.1))) == shipped
    assert canonical(Job("single-dg-harmonic", "lrmpc", estimator=True)) == shipped
    assert canonical(Job("single-dg-harmonic", "rmpc", estimator=False)) == Job(
        "single-dg-harmonic", "rmpc"
    )
    assert shipped.runs_estimator and not Job("single-dg-harmonic", "pi").runs_estimator
    assert canonical(Job("single-dg-harmonic", "lrmpc", s1_kva=25.0)) != shipped
    merged = unique_jobs([shipped, Job("single-dg-harmonic", "lrmpc", s1_kva=100.0, series=True)])
    assert merged == [shipped] and merged[0].series


def test_job_rejects_bad_variations():
    with pytest.raises(ValueError, match="s1_kva"):
        Job("single-dg-harmonic", "lrmpc", s1_kva=-5.0)
    with pytest.raises(ValueError, match="uncertainty"):
        Job("single-dg-harmonic", "lrmpc", uncertainty=(0.1, 0.2))
    with pytest.raises(ValueError, match="s1_kva"):
        build_scenario(Job("two-dg-droop", "lrmpc", s1_kva=50.0))  # no harmonic load


def test_build_scenario_applies_the_variations():
    sc = build_scenario(
        Job("table2-5-7-11-thd30.83", "mpc", s1_kva=40.0, uncertainty=(-0.1, 0.3, 0.05))
    )
    (h,) = [ld for ld in sc.loads if ld.type == "harmonic"]
    assert h.S1 == 40e3 and h.thd == 30.83 and h.orders == (5, 7, 11)
    unc = sc.dgs["dg1"].uncertainty
    assert (unc.dR_rel, unc.dL_rel, unc.dC_rel) == (-0.1, 0.3, 0.05)


def test_box_grid_and_deviation():
    grid = robustness.box_grid(((-1.0, 1.0), (-1.5, 0.0, 1.5), (1.0,)))
    assert len(grid) == 6 and (-1.0, -1.5, 1.0) in grid
    assert robustness.deviation((1.0, -1.5, 1.0)) == (0.1, -0.3, 0.1)
    assert robustness.inside_box((1.0, -1.0, 0.0)) and not robustness.inside_box((1.0, 1.5, 0.0))
    with pytest.raises(ValueError, match="levels"):
        robustness.box_grid(((1.0,), ()))


def test_crossing_reads_a_piecewise_linear_curve():
    x = [10.0, 20.0, 40.0]
    assert crossing(x, [1.0, 2.0, 4.0], 3.0) == pytest.approx(30.0)
    assert crossing(x, [1.0, 2.0, 4.0], 1.0) == pytest.approx(10.0)
    assert crossing(x, [1.0, 2.0, 4.0], 0.5) is None
    assert crossing(x, [1.0, None, 4.0], 3.0) is None
    with pytest.raises(ValueError, match="lengths"):
        crossing(x, [1.0], 1.0)


def _record(e_d: np.ndarray, T_s: float = 250e-6) -> RunRecord:
    n = e_d.size
    t = np.arange(n) * T_s
    x = np.zeros((n, 4))
    x[:, 0] = 490.0 + e_d
    r = np.tile([490.0, 0.0], (n, 1))
    meta = {"T_s": T_s, "f0": 60.0, "thd_window_s": [0.0, n * T_s]}
    return RunRecord(meta=meta, dgs={"dg1": {"t": t, "x_true": x, "x_meas": x, "r": r}})


def test_ripple_tells_the_loads_harmonic_from_an_oscillation():
    t = np.arange(400) * 250e-6  # 0.1 s: 10 Hz resolution
    load = dq_ripple(_record(3.0 * np.sin(2 * np.pi * 360 * t)), "dg1")
    assert load["v_d_ripple_hz"] == pytest.approx(360.0)
    assert load["v_d_ripple_rms_v"] == pytest.approx(3.0 / np.sqrt(2), rel=1e-6)
    assert load["ripple_from_load"] is True
    own = dq_ripple(_record(5.0 * np.sin(2 * np.pi * 80 * t) + 2.0), "dg1")
    assert own["v_d_ripple_hz"] == pytest.approx(80.0) and own["ripple_from_load"] is False
    summary = {"status_counts": {"optimal": 700, "candidate": 100}, "v_d_mean_error": -12.0}
    summary |= {"constraint_violations": 0, "thd_percent": 9.0}
    text = failure_mode(summary, own)
    assert "100 fallbacks (candidate 100)" in text and "v_d offset -12.0 V" in text
    assert "oscillation at 80 Hz" in text
    healthy = {"status_counts": {"optimal": 800}, "v_d_mean_error": 0.01, "thd_percent": 2.0}
    assert failure_mode(healthy, load) == "none"


# -- the --quick reproduction against independent runs ----------------------------------
# about 30 s of CPU; the timeouts leave room for a machine shared with other runs
QUICK_TIMEOUT_S = 840


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    cmd = script_command("lrmpc-reproduce", "lrmpc_ros.apps.reproduce.cli")
    proc = subprocess.run(
        cmd + ["--quick", "--jobs", "2", "--out", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=QUICK_TIMEOUT_S,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, (out / "report.md").read_text(), json.loads((out / "results.json").read_text())


def _report_rows(report: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in report.splitlines()
        if line.startswith("| ")
    ]


def _thd_row(report: str, scenario: str, controller: str) -> list[str]:
    """The cells of the paper-table row of ``scenario`` and ``controller``: scenario, load,
    controller, THD ours, THD paper, ours - paper, bare LC filter, fallbacks, violations."""
    found = [
        r for r in _report_rows(report) if len(r) == 9 and r[0] == scenario and r[2] == controller
    ]
    assert len(found) == 1, f"{scenario}, {controller}: {len(found)} rows"
    return found[0]


def _thd_from_waveform(rec: RunRecord) -> float:
    """Mean over the phases of the THD of the terminal voltage over the scenario's window."""
    t = rec.fine["t"]
    w0, w1 = rec.meta["thd_window_s"]
    m = (t >= w0 - 1e-9) & (t < w1 - 1e-9)
    v = rec.fine["dg1.v_abc"][:, m]
    return float(
        np.mean([metrics.thd_percent(v[ph], rec.meta["fine_dt"], 60.0) for ph in range(3)])
    )


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_quick_writes_every_section_and_figure(quick):
    out, report, results = quick
    for heading in SECTIONS:
        assert heading in report, heading
    for name in FIGURES:
        assert (out / name).stat().st_size > 1000, name
        assert f"![{name}]({name})" in report
    assert results["meta"]["quick"] is True and results["meta"]["failed_runs"] == 0
    assert set(results) >= {"paper_tables", "droop", "robustness", "rating", "departures", "runs"}
    assert "commissioned" in results and "previewed" in results


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_the_commissioned_tube_is_that_of_runs_at_the_estimate(quick):
    """The commissioned section's single-dg-harmonic row (--quick runs it) against runs
    made here: lrmpc with its filter estimate on gives the estimate; lrmpc and rmpc with
    the model there give the tubes, the coverage and the THD the report prints."""
    from lrmpc_ros.apps.orchestrator.commissioning import MODEL_KEYS
    from lrmpc_ros.apps.orchestrator.settings import default_settings

    _, report, results = quick
    scenario = load_scenario("single-dg-harmonic")

    def run(controller, **lrmpc):
        settings = default_settings(scenario.dg_names, controller)
        settings["dg1"]["lrmpc"].update(lrmpc)
        rec, timing = run_inprocess(scenario, controller, 0, settings, progress=False)
        return summarize(rec, **timing)["dgs"]["dg1"]

    theta = run("lrmpc", **{"mpc.lrmpc_filter_estimate": True})["filter_estimate"]["dR_dL_dC"]
    model = dict(zip(MODEL_KEYS, theta, strict=True))
    lr, rm = run("lrmpc", **model), run("rmpc", **model)
    (row,) = [r for r in results["commissioned"]["rows"] if r["scenario"] == "single-dg-harmonic"]
    assert row["estimate_dR_dL_dC"] == theta
    t = row["commissioned"]
    a, b = lr["tube"]["v_d"]["mean_thd_window"], rm["tube"]["v_d"]["mean_thd_window"]
    assert t["ratio_thd_window"] == a / b
    assert t["ratio"] == lr["tube"]["v_d"]["mean"] / rm["tube"]["v_d"]["mean"]
    assert t["lrmpc_w_coverage"] == lr["w_coverage"] and t["rmpc_w_coverage"] == rm["w_coverage"]
    assert t["lrmpc_thd_percent"] == lr["thd_percent"]
    cells = [r for r in _report_rows(report) if r[0] == "single-dg-harmonic" and len(r) == 7]
    assert [c[3] for c in cells if c[1].startswith("at the estimate")] == [f"{a / b:.3f}"]


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_the_previewed_tube_is_that_of_runs_with_the_overlays(quick):
    """The previewed section's single-dg-harmonic rows against runs made here with the
    two overlay files given as params files after the shipped ones (what a user does):
    lrmpc with config/lrmpc_w2_periodic.yaml (and config/lrmpc_ripple_envelope.yaml),
    rmpc shipped (with the envelope)."""
    from lrmpc_ros.apps.orchestrator.settings import dg_settings
    from lrmpc_ros.common.config_paths import config_dir

    _, report, results = quick
    scenario = load_scenario("single-dg-harmonic")
    cfg = config_dir()

    def run(controller, *overlays):
        files = [cfg / "lrmpc.yaml", *(cfg / o for o in overlays), cfg / "gp_estimator.yaml"]
        settings = {"dg1": dg_settings(files, "dg1", controller)}
        rec, timing = run_inprocess(scenario, controller, 0, settings, progress=False)
        return summarize(rec, **timing)["dgs"]["dg1"]

    preview, envelope = "lrmpc_w2_periodic.yaml", "lrmpc_ripple_envelope.yaml"
    (row,) = [r for r in results["previewed"]["rows"] if r["scenario"] == "single-dg-harmonic"]
    for label, lrmpc, rmpc in (
        ("w_2 previewed", (preview,), ()),
        ("w_2 previewed, ripple envelope", (preview, envelope), (envelope,)),
    ):
        lr, rm = run("lrmpc", *lrmpc), run("rmpc", *rmpc)
        t = row[label]
        a, b = lr["tube"]["v_d"]["mean_thd_window"], rm["tube"]["v_d"]["mean_thd_window"]
        assert t["ratio_thd_window"] == a / b, label
        assert t["lrmpc_w_coverage"] == lr["w_coverage"], label
        assert t["lrmpc_thd_percent"] == lr["thd_percent"], label
        assert lr["w2_preview_share"] > 0.5, label
    cells = [r for r in _report_rows(report) if r[0] == "single-dg-harmonic" and len(r) == 7]
    assert [c[1] for c in cells if c[1].startswith("w_2 previewed")] == [
        "w_2 previewed",
        "w_2 previewed, ripple envelope",
    ]


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_the_papers_values_in_the_report_are_the_papers(quick):
    _, report, results = quick
    rows = {
        (r["scenario"], r["controller"]): r
        for t in results["paper_tables"]["tables"]
        for r in t["rows"]
    }
    for (scenario, controller), value in PAPER.items():
        assert rows[(scenario, controller)]["paper_thd_percent"] == value
        assert _thd_row(report, scenario, controller)[4] == f"{value:.2f}", scenario
    reported = {k for k, r in rows.items() if r["paper_thd_percent"] is not None}
    assert reported == set(PAPER)


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_report_numbers_are_the_runs_numbers(quick):
    _, report, results = quick
    rec, timing = run_inprocess(
        load_scenario("single-dg-harmonic"), "lrmpc", 0, None, progress=False
    )
    thd = summarize(rec, **timing)["dgs"]["dg1"]["thd_percent"]
    assert thd == pytest.approx(_thd_from_waveform(rec), rel=1e-12)
    run = results["runs"]["single-dg-harmonic/lrmpc"]["summary"]["dgs"]["dg1"]
    assert run["thd_percent"] == thd
    cells = _thd_row(report, "single-dg-harmonic", "lrmpc")
    assert cells[1] == "5/7 at 38 % (100 kVA)"
    assert cells[3:6] == [f"{thd:.2f}", "2.01", f"{thd - 2.01:+.2f}"]
    assert cells[6] == f"{_bare_filter_thd(rec, load_scenario('single-dg-harmonic')):.2f}"


def _bare_filter_thd(rec, scenario) -> float:
    """The bare LC filter's THD with the run's load current, computed here on its own:
    per phase, DFT over the window, |V_h| = |Z(j h w_0)| |I_h| for h >= 2 with
    Z = (R + j w L) || 1 / (j w C), V_1 the measured fundamental."""
    p = scenario.dgs["dg1"].true_params
    t = rec.fine["t"]
    m = (t >= 0.1 - 1e-12) & (t < 0.2 - 1e-12)
    n, cycles = int(m.sum()), 6
    out = []
    for ph in range(3):
        V = np.fft.rfft(rec.fine["dg1.v_abc"][ph, m])
        current = np.fft.rfft(rec.fine["dg1.i_o_abc"][ph, m])
        harm = 0.0
        for h in range(2, 51):
            w = 2 * np.pi * 60.0 * h
            z_l, z_c = p.R_f + 1j * w * p.L_f, 1 / (1j * w * p.C_f)
            harm += abs(z_l * z_c / (z_l + z_c) * current[h * cycles]) ** 2
        out.append(100 * np.sqrt(harm) / abs(V[cycles]))
    assert n == 4000
    return float(np.mean(out))


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_the_rating_sweep_reports_the_varied_run(quick, tmp_path):
    """The varied run, redone from a scenario file of its own with the GP estimator on
    (run_inprocess's default; the reproduction runs rmpc without it)."""
    _, report, results = quick
    raw = yaml.safe_load(scenario_path("table2-5-7-11-thd30.83").read_text())
    for ld in raw["loads"]:
        if ld["type"] == "harmonic":
            ld["S1"] = 25e3
    path = tmp_path / "table2-25kva.yaml"
    path.write_text(yaml.safe_dump(raw))
    rec, _ = run_inprocess(load_scenario(path), "rmpc", 0, None, progress=False)
    thd = _thd_from_waveform(rec)
    (case,) = results["rating"]["cases"]
    i = results["rating"]["ratings_kva"].index(25.0)
    assert case["controllers"]["rmpc"]["thd_percent"][i] == pytest.approx(thd, rel=1e-12)
    (cells,) = [r for r in _report_rows(report) if r[0] == "25"]
    assert cells[2] == f"{thd:.3f}"  # columns: S1, lrmpc, rmpc, mpc, pi


@pytest.mark.slow
@pytest.mark.timeout(QUICK_TIMEOUT_S + 60)
def test_the_paper_preset_is_the_literal_formulation(quick):
    _, report, results = quick
    preset = results["departures"]["paper_preset"]
    assert preset["settings"] == {
        "mpc.cost": "paper",
        "mpc.initial_constraint": "measured",
        "mpc.reference_integral_gain": 0.0,
        "mpc.stage_reference": "steady",
        "mpc.harmonic_compensation": "none",
    }
    (lrmpc,) = [r for r in preset["rows"] if r["controller"] == "lrmpc"]
    shipped = results["runs"]["single-dg-harmonic/lrmpc"]["summary"]["dgs"]["dg1"]
    assert lrmpc["thd_percent"] == shipped["thd_percent"]
    literal = results["runs"][lrmpc["paper_run"]]["summary"]["dgs"]["dg1"]
    assert lrmpc["paper_choice_thd_percent"] == literal["thd_percent"]
    assert lrmpc["fallbacks"] == literal["fallbacks"]
    assert "no controller option selects it" in report
