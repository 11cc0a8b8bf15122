"""report.md and results.json of ``lrmpc-reproduce``, from the sections' results.

Every number printed here is read from the sections' results (themselves read from the
runs' summaries), never computed again, so report.md and results.json agree; results.json
also holds every run's full summary.json under its label.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.reproduce.runs import Runs

#: issue 11's targets, checked (not tuned for) at the top of the report
TARGET_LRMPC_THD_PERCENT = 2.0
TARGET_MARGIN_RATIO = 0.25
TARGET_W_COVERAGE = 0.99
TARGET_WALL_S = 300.0


def _f(v: Any, nd: int = 2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def _d(v: Any, nd: int = 2) -> str:
    return "-" if v is None else f"{v:+.{nd}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table; a "|" inside a cell (a norm) is escaped."""

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

    return [line(header), "|" + "---|" * len(header), *(line(r) for r in rows)]


def paper_table_lines(table: dict[str, Any]) -> list[str]:
    lines = [f"### {table['name']}: {table['title']}", ""]
    rows = [
        [
            r["scenario"],
            r["load"],
            r["controller"],
            _f(r["thd_percent"]) if r["run"] else "not run (--quick)",
            _f(r["paper_thd_percent"]),
            _d(r["difference"]),
            _f(r.get("passive_thd_percent")),
            str(r["fallbacks"]) if r["fallbacks"] is not None else "-",
            str(r["violations"]) if r["violations"] is not None else "-",
        ]
        for r in table["rows"]
    ]
    lines += _table(
        [
            "scenario",
            "harmonic load",
            "controller",
            "THD ours %",
            "THD paper %",
            "ours - paper",
            "bare LC filter %",
            "fallbacks",
            "violations",
        ],
        rows,
    )
    order = [
        f"{case}: ours {' < '.join(v['ours']) or '-'}; paper {' < '.join(v['paper']) or '-'}"
        for case, v in table["ranking"].items()
    ]
    note = (
        "bare LC filter: the THD the passive filter alone (true R_f, L_f, C_f, a stiff "
        "sinusoidal inverter voltage) would give with the run's own load current, "
        "|Z(h f_0)| I_o,h per harmonic."
    )
    ranking = ["", "Ranking (lowest THD first):", ""] + [f"- {o}" for o in order]
    return lines + ["", note] + ranking + [""]


def tube_lines(tube: list[dict[str, Any]]) -> list[str]:
    rows = [
        [
            t["scenario"],
            _f(t["lrmpc_v_d_margin_mean"], 1),
            _f(t["rmpc_v_d_margin_mean"], 1),
            _f(t["ratio"], 3),
            _f(t.get("ratio_thd_window"), 3),
            _f(t.get("lrmpc_design_w_share"), 3),
            _f(t["lrmpc_w_coverage"], 4),
            _f(t.get("lrmpc_w_coverage_learned"), 4),
            _f(t["rmpc_w_coverage"], 4),
        ]
        for t in tube
    ]
    return [
        "### Tube margins: the learned set against the worst case",
        "",
        "Mean tightening of the v_d constraint over the run, and the same ratio over the THD "
        "window (steady state: the learned sets need 99 realised errors of a regime, 25 ms, "
        "before they replace the design sets after a start or a load change); `w_coverage` "
        "is the fraction of steps whose realised disturbance lay inside the set used "
        '("-": not in the summary). "lrmpc on the design W" is the share of lrmpc\'s steps '
        "whose set was still rmpc's whole design set (no learned W-hat_1 or L2 yet): each "
        "such step has rmpc's margin, so the ratio over the run cannot be below that share "
        'whatever the learned sets are. "learned sets": lrmpc\'s coverage over the periods '
        "that started on a learned W-hat (the others are rmpc's design set's).",
        "",
        *_table(
            [
                "scenario",
                "lrmpc v_d margin [V]",
                "rmpc v_d margin [V]",
                "lrmpc / rmpc",
                "lrmpc / rmpc, THD window",
                "lrmpc on the design W",
                "lrmpc w_coverage",
                "lrmpc w_coverage, learned sets",
                "rmpc w_coverage",
            ],
            rows,
        ),
        "",
    ]


#: the columns after the first two of a tube comparison table (:func:`_tube_pair_cells`)
TUBE_PAIR_COLUMNS = [
    "lrmpc / rmpc v_d [V], THD window",
    "ratio, THD window",
    "ratio, whole run",
    "w_coverage lrmpc / rmpc",
    "THD lrmpc / rmpc [%]",
]


def _tube_pair_cells(t: dict[str, Any] | None) -> list[str]:
    """The :data:`TUBE_PAIR_COLUMNS` cells of one lrmpc / rmpc pair
    (:func:`~lrmpc_ros.apps.reproduce.commissioned.tube_against`; None: not run)."""
    t = t or {}
    return [
        f"{_f(t.get('lrmpc_v_d_mean_thd_window'), 1)} / {_f(t.get('rmpc_v_d_mean_thd_window'), 1)}",
        _f(t.get("ratio_thd_window"), 3),
        _f(t.get("ratio"), 3),
        f"{_f(t.get('lrmpc_w_coverage'), 4)} / {_f(t.get('rmpc_w_coverage'), 4)}",
        f"{_f(t.get('lrmpc_thd_percent'), 3)} / {_f(t.get('rmpc_thd_percent'), 3)}",
    ]


def _tube_goal_met(pairs) -> list[bool]:
    """Per lrmpc / rmpc pair run: ratio over the THD window and lrmpc's w_coverage on target."""
    return [
        t["ratio_thd_window"] <= TARGET_MARGIN_RATIO and t["lrmpc_w_coverage"] >= TARGET_W_COVERAGE
        for t in pairs
        if t and t["ratio_thd_window"] is not None and t["lrmpc_w_coverage"] is not None
    ]


def commissioned_lines(section: dict[str, Any]) -> list[str]:
    """lrmpc / rmpc tubes at the nominal model and at the commissioned one."""
    rows = []
    for r in section["rows"]:
        theta = r["estimate_dR_dL_dC"]
        for label, t in (("nominal", r["nominal"]), ("at the estimate", r["commissioned"])):
            if label != "nominal" and theta is not None:
                label = f"{label} ({', '.join(f'{100 * v:+.1f}' for v in theta)} %)"
            rows.append([r["scenario"], label, *_tube_pair_cells(t)])
    return [
        "### Tube margins at a commissioned model",
        "",
        "A first lrmpc run with its filter estimate on (`mpc.lrmpc_filter_estimate`); then "
        "lrmpc and rmpc with the model at that run's last estimate (`mpc.model_d*_rel`, "
        "what `lrmpc-launch --commission` does; docs/preview.md section 7). Mean v_d "
        'tightening, lrmpc / rmpc on the same model ("-": not run with --quick).',
        "",
        *_table(["scenario", "model", *TUBE_PAIR_COLUMNS], rows),
        "",
    ]


def previewed_lines(section: dict[str, Any]) -> list[str]:
    """lrmpc / rmpc tubes at the nominal model with lrmpc's model error previewed."""
    rows = []
    for r in section["rows"]:
        for label in section["settings"]:
            rows.append([r["scenario"], label, *_tube_pair_cells(r[label])])
    return [
        "### Tube margins with the model error previewed (opt-in)",
        "",
        "One run each at the nominal model: lrmpc with `mpc.lrmpc_w2: periodic` "
        "(config/lrmpc_w2_periodic.yaml: half of its model error, one ripple period back, in "
        "the nominal model; W_2 the bound of what is left; docs/preview.md section 8) against "
        "the shipped rmpc, and both with the ripple envelope too "
        "(config/lrmpc_ripple_envelope.yaml: rmpc's design W_2 sized for the harmonic "
        "loads, which lrmpc uses until its learned sets exist). Single-DG only: under droop "
        "the preview is off, and the envelope destabilises lrmpc on four-dg-droop.",
        "",
        *_table(["scenario", "setting", *TUBE_PAIR_COLUMNS], rows),
        "",
    ]


def droop_lines(droop: dict[str, Any]) -> list[str]:
    lines = [f"## Two-DG droop ({droop['scenario']})", ""]
    rows = []
    for r in droop["rows"]:
        if not r.get("dgs"):
            rows.append([r["controller"], r.get("error") or "not run (--quick)"] + ["-"] * 7)
            continue
        dgs = list(r["dgs"].values())
        bus = next(iter(r["buses"].values()), {})
        rows.append(
            [
                r["controller"],
                f"{_f(r['p_ratio'], 4)} ({_f(r['p_ratio_expected'], 4)})",
                f"{_f(r['q_ratio'], 4)} ({_f(r['q_ratio_expected'], 4)})",
                " / ".join(_f(d["f_hz"], 4) for d in dgs),
                " / ".join(_d(d["f_minus_droop_line_hz"], 5) for d in dgs),
                _f(bus.get("v_pu"), 4),
                _f(bus.get("f_hz"), 4),
                " / ".join(_f(d["thd_percent"], 3) for d in dgs),
                _f(bus.get("thd_percent"), 3),
            ]
        )
    lines += _table(
        [
            "controller",
            "P1/P2 (m2/m1)",
            "Q1/Q2 (n2/n1)",
            "f per DG [Hz]",
            "f - droop line [Hz]",
            "load bus [pu]",
            "load bus f [Hz]",
            "THD per DG %",
            "load bus THD %",
        ],
        rows,
    )
    window = next((r["window_s"] for r in droop["rows"] if r.get("window_s")), None)
    return lines + ["", f"Steady state: {window} s (the THD window after the last event).", ""]


def _grid_cell(r: dict[str, Any]) -> str:
    if r["run"] is None:
        return "-"
    if r["thd_percent"] is None:
        return r["error"] or "n/a"
    cell = f"{r['thd_percent']:.3g}"
    if r["violations"]:
        cell += f" ({r['violations']} viol.)"
    if r["status"] not in (None, "ok"):
        cell += f" {r['status']}"
    return cell


def robustness_lines(robust: dict[str, Any]) -> list[str]:
    box = robust["box"]
    r_levels, l_levels, c_levels = robust["levels"]
    lines = [
        f"## Robustness sweep ({robust['scenario']})",
        "",
        f"True filter off the nominal by multiples of the design box |dR| <= {box['dR_rel']} R_f, "
        f"|dL| <= {box['dL_rel']} L_f, |dC| <= {box['dC_rel']} C_f; the controllers keep the "
        "nominal model. Cells: voltage THD % (constraint violations, status if not ok).",
        "",
    ]
    verdict_rows = [
        [
            c,
            f"{v['box_vertices_without_violation']} of {v['box_vertices_run']}",
            _f(v["worst_thd_inside_box"], 3),
            str(v["points_beyond_box_with_violations"]),
        ]
        for c, v in robust["per_controller"].items()
    ]
    lines += _table(
        [
            "controller",
            "box vertices without violation",
            "worst THD inside the box %",
            "points beyond the box with violations",
        ],
        verdict_rows,
    )
    for c in robust["per_controller"]:
        for sr in r_levels:
            mine = [r for r in robust["rows"] if r["controller"] == c and r["levels"][0] == sr]
            cells = {(r["levels"][1], r["levels"][2]): _grid_cell(r) for r in mine}
            l_used = [s for s in l_levels if any(k[0] == s for k in cells)]
            c_used = [s for s in c_levels if any(k[1] == s for k in cells)]
            lines += ["", f"{c}, dR = {sr * box['dR_rel']:+.2f} R_f (rows dC, columns dL):", ""]
            lines += _table(
                ["dC \\ dL"] + [f"{s * box['dL_rel']:+.2f}" for s in l_used],
                [
                    [f"{sc * box['dC_rel']:+.2f}"] + [cells.get((sl, sc), "-") for sl in l_used]
                    for sc in c_used
                ],
            )
    return lines + [""]


def rating_lines(rating: dict[str, Any]) -> list[str]:
    lines = [
        "## Nonlinear-load rating sweep (Table II)",
        "",
        "The paper states no rating for the nonlinear load; the shipped files use "
        "100 kVA. Voltage THD % per fundamental rating S1 at each case's current THD:",
        "",
    ]
    ratings = rating["ratings_kva"]
    for case in rating["cases"]:
        curves = case["controllers"]
        lines += [f"{case['scenario']}:", ""]
        lines += _table(
            ["S1 [kVA]"] + list(curves),
            [
                [f"{s:g}"] + [_f(curves[c]["thd_percent"][i], 3) for c in curves]
                for i, s in enumerate(ratings)
            ],
        )
        lines.append("")
    lines += [
        "Where the paper's values lie on these curves (the rating at which our THD equals the "
        "paper's; a reading, not a setting):",
        "",
    ]
    rows = []
    for case in rating["cases"]:
        for c, v in case["controllers"].items():
            if v["paper_thd_percent"] is None:
                continue
            if v["paper_rating_kva"] is not None:
                reading = f"{v['paper_rating_kva']:.1f} kVA"
            else:
                reading = f"none: the paper's value is {v['paper_side']} our curve"
            rows.append([case["scenario"], c, _f(v["paper_thd_percent"]), reading])
    lines += _table(["scenario", "controller", "THD paper %", "rating reading"], rows)
    spans = [
        f"{c} {v['min']:.1f}-{v['max']:.1f} kVA"
        for c, v in rating["reading_span_kva"].items()
        if v["min"] is not None
    ]
    if spans:
        lines += ["", "Span of the readings over the cases: " + "; ".join(spans) + "."]
    return lines + [""]


def departure_lines(dep: dict[str, Any]) -> list[str]:
    preset = dep["paper_preset"]
    settings = ", ".join(f"`{k}: {v}`" for k, v in preset["settings"].items())
    lines = [
        f"## The paper's literal formulation (`paper` preset, {dep['scenario']})",
        "",
        f"Settings over the shipped config: {settings}.",
        "",
    ]
    lines += _table(
        [
            "controller",
            "THD shipped %",
            "THD paper preset %",
            "difference",
            "fallbacks",
            "failure mode",
        ],
        [
            [
                r["controller"],
                _f(r["thd_percent"]),
                _f(r["paper_choice_thd_percent"]),
                _d(r["difference"]),
                str(r["fallbacks"]),
                r["failure_mode"] or "-",
            ]
            for r in preset["rows"]
        ],
    )
    lines += ["", "Not run, no option for it yet:", ""] + [f"- {o}" for o in dep["options_needed"]]
    lines += ["", "## What each departure from the paper does", ""]
    lines += _table(
        [
            "departure",
            "controller",
            "ours",
            "the paper's",
            "THD ours %",
            "THD paper's choice %",
            "difference",
            "failure mode",
        ],
        [
            [
                r["name"],
                r["controller"],
                r["ours"],
                r["paper"],
                _f(r["thd_percent"]),
                _f(r["paper_choice_thd_percent"]),
                _d(r["difference"]),
                r["failure_mode"] or "-",
            ]
            for r in dep["departures"]
        ],
    )
    return lines + [""]


def _count(v: int | None) -> str:
    return "-" if v is None else str(v)


def _mode(row: dict[str, Any]) -> str:
    """A departure row's failure mode, or why it has none."""
    if row["paper_run"] is None or row["reference_run"] is None:
        return "not run (--quick)"
    return row["failure_mode"] or "-"


def _check(ok: bool | None) -> str:
    return "not measured" if ok is None else ("yes" if ok else "**no**")


def acceptance_lines(sections: dict[str, Any], meta: dict[str, Any]) -> list[str]:
    """Issue 11's "done when", measured on this reproduction."""
    tables = {t["name"]: t for t in sections["paper_tables"]["tables"]}
    va = [r for r in tables["Sec. V-A"]["rows"] if r["controller"] == "lrmpc"][0]
    lowest = [
        v["lrmpc_lowest"]
        for name in ("Table II", "Table III")
        for v in tables[name]["ranking"].values()
        if v["lrmpc_lowest"] is not None
    ]
    passive = [
        v["lrmpc_at_or_below_passive"]
        for name in ("Table II", "Table III")
        for v in tables[name]["ranking"].values()
        if v["lrmpc_at_or_below_passive"] is not None
    ]
    tube = {t["scenario"]: t for t in sections["paper_tables"]["tube"]}.get(va["scenario"], {})
    ratio, cov = tube.get("ratio"), tube.get("lrmpc_w_coverage")
    ratio_steady = tube.get("ratio_thd_window")
    design_share = tube.get("lrmpc_design_w_share")
    lr = sections["robustness"]["per_controller"]["lrmpc"]
    commissioned_ok = _tube_goal_met(r["commissioned"] for r in sections["commissioned"]["rows"])
    checked = sections["previewed"]["settings"][-1]
    previewed_ok = _tube_goal_met(r[checked] for r in sections["previewed"]["rows"])
    wall = meta["wall_time_s"]
    items = [
        (
            f"lrmpc <= {TARGET_LRMPC_THD_PERCENT} % on {va['scenario']}",
            f"{_f(va['thd_percent'], 3)} %",
            None if va["thd_percent"] is None else va["thd_percent"] <= TARGET_LRMPC_THD_PERCENT,
        ),
        (
            "lrmpc lowest on every Table II / III row run",
            f"{sum(lowest)} of {len(lowest)}",
            all(lowest) if lowest else None,
        ),
        (
            "lrmpc at or below the bare LC filter on every Table II / III row run",
            f"{sum(passive)} of {len(passive)}",
            all(passive) if passive else None,
        ),
        (
            f"mean v_d margin lrmpc / rmpc <= {TARGET_MARGIN_RATIO}",
            f"{_f(ratio, 3)} over the run (at least {_f(design_share, 3)}: the share of "
            f"steps on the design W), {_f(ratio_steady, 3)} over the THD window",
            None if ratio is None else ratio <= TARGET_MARGIN_RATIO,
        ),
        (
            f"lrmpc w_coverage >= {TARGET_W_COVERAGE}",
            _f(cov, 4),
            None if cov is None else cov >= TARGET_W_COVERAGE,
        ),
        (
            f"at the commissioned model: lrmpc / rmpc <= {TARGET_MARGIN_RATIO} over the THD "
            f"window with lrmpc w_coverage >= {TARGET_W_COVERAGE}, rows run",
            f"{sum(commissioned_ok)} of {len(commissioned_ok)}",
            all(commissioned_ok) if commissioned_ok else None,
        ),
        (
            f"with the model error previewed and the ripple envelope (opt-in, one run at the "
            f"nominal model): lrmpc / rmpc <= {TARGET_MARGIN_RATIO} over the THD window with "
            f"lrmpc w_coverage >= {TARGET_W_COVERAGE}, rows run",
            f"{sum(previewed_ok)} of {len(previewed_ok)}",
            all(previewed_ok) if previewed_ok else None,
        ),
        (
            "lrmpc without violation on every vertex of the box run",
            f"{lr['box_vertices_without_violation']} of {lr['box_vertices_run']}",
            lr["box_vertices_without_violation"] == lr["box_vertices_run"]
            if lr["box_vertices_run"]
            else None,
        ),
        (
            f"wall time <= {TARGET_WALL_S:.0f} s with --jobs {meta['jobs']}",
            f"{wall:.0f} s ({meta['cpu_time_s']:.0f} s of CPU; load average "
            f"{meta['load_average_at_start']:.1f} at the start)",
            None if meta["quick"] else wall <= TARGET_WALL_S,
        ),
    ]
    return [
        "## Issue 11: done when",
        "",
        *_table(["target", "measured", "met"], [[a, b, _check(c)] for a, b, c in items]),
        "",
    ]


def write_report(
    out: Path, sections: dict[str, Any], figures: list[str], meta: dict[str, Any]
) -> Path:
    lines = [
        "# Reproduction of the paper's results (`lrmpc-reproduce`)",
        "",
        f"{meta['runs']} closed-loop runs (in-process, seed 0, shipped config; "
        f"{'--quick: a short list, not the full tables' if meta['quick'] else 'full list'}), "
        f"{meta['jobs']} worker processes, {meta['wall_time_s']:.0f} s wall time "
        f"({meta['cpu_time_s']:.0f} s of CPU), "
        f"{meta['failed_runs']} failed runs. The paper's values are printed beside ours; they "
        "are never a target of any setting. results.json holds every number below and each "
        "run's summary.json.",
        "",
    ]
    lines += acceptance_lines(sections, meta)
    lines += ["## Tables II-IV (voltage THD)", ""]
    for table in sections["paper_tables"]["tables"]:
        lines += paper_table_lines(table)
    lines += tube_lines(sections["paper_tables"]["tube"])
    lines += commissioned_lines(sections["commissioned"])
    lines += previewed_lines(sections["previewed"])
    lines += droop_lines(sections["droop"])
    lines += robustness_lines(sections["robustness"])
    lines += rating_lines(sections["rating"])
    lines += departure_lines(sections["departures"])
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def write_results(out: Path, sections: dict[str, Any], runs: Runs, meta: dict[str, Any]) -> Path:
    """results.json: the meta, every section's results and every run (summary, ripple)."""
    data = {
        "meta": meta,
        **sections,
        "runs": {
            job.label: {k: r.get(k) for k in ("summary", "ripple", "error", "wall_s")}
            for job, r in runs.items()
        },
    }
    path = out / "results.json"
    path.write_text(json.dumps(_json_safe(data), indent=1, allow_nan=False) + "\n")
    return path


def _json_safe(v: Any) -> Any:
    """``v`` with every non-finite float as None (JSON has no NaN)."""
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
