"""The report's figures (matplotlib, Agg, PNG): what a reader of the paper looks for.

dq voltages of the four controllers overlaid, THD bars per table (ours beside the
paper's), the GP prediction with its band, lrmpc against rmpc tube margins, the droop
P / Q / f, the rating sweep and the robustness heat map. Each function draws from the
sections' results (and the kept per-step arrays) and returns the file name, or None
when the runs it needs were not part of this reproduction.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from lrmpc_ros.apps.reproduce import droop, paper_tables, robustness
from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.runs import Runs

MS = 1e3
#: the fundamental whose last two cycles the dq zoom shows [Hz]
ZOOM_CYCLES_HZ = 60.0


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path, name: str) -> str:
    plt = _pyplot()
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _events(ax, events) -> None:
    for t, _ in events:
        ax.axvline(t * MS, color="0.6", lw=0.7, ls="--")


def dq_voltages(runs: Runs, out: Path) -> str | None:
    """v_d, v_q (true) of every controller on the figure scenario, overlaid: the whole run
    (left) and its last two fundamental cycles (right, where the controllers differ)."""
    series = {
        c: runs.series(Job(paper_tables.FIGURE_SCENARIO, c)) for c in paper_tables.CONTROLLERS
    }
    series = {c: s for c, s in series.items() if s}
    if not series:
        return None
    plt = _pyplot()
    fig, axs = plt.subplots(2, 2, figsize=(12, 6), sharex="col", width_ratios=(2, 1))
    first = next(iter(series.values()))["dgs"]["dg1"]
    t_end = float(first["t"][-1])
    zoom = first["t"] >= t_end - 2.0 / ZOOM_CYCLES_HZ
    for c, s in series.items():
        d = s["dgs"]["dg1"]
        for i in range(2):
            axs[i][0].plot(d["t"] * MS, d["x_true"][:, i], lw=0.8, color=_colour(c), label=c)
            axs[i][1].plot(d["t"][zoom] * MS, d["x_true"][zoom, i], lw=1.0, color=_colour(c))
    for i, name in enumerate(("v_d", "v_q")):
        axs[i][0].plot(first["t"] * MS, first["r"][:, i], "k--", lw=0.7, label="reference")
        axs[i][1].plot(first["t"][zoom] * MS, first["r"][zoom, i], "k--", lw=0.7)
        _events(axs[i][0], next(iter(series.values()))["events"])
        axs[i][0].set_ylabel(f"{name} [V]")
        for ax in axs[i]:
            ax.grid(alpha=0.3)
    axs[0][0].legend(loc="lower right", ncol=5, fontsize=8)
    axs[0][0].set_title(f"{paper_tables.FIGURE_SCENARIO}: capacitor voltage in dq")
    axs[0][1].set_title("last two cycles")
    for ax in axs[1]:
        ax.set_xlabel("t [ms]")
    return _save(fig, out, "dq_voltages.png")


def _colour(controller: str) -> str:
    """One colour per controller in every figure."""
    return f"C{paper_tables.CONTROLLERS.index(controller)}"


def thd_bars(tables: list[dict[str, Any]], out: Path) -> str:
    """Per table and case, our THD (solid) beside the paper's (hatched), one colour per
    controller throughout."""
    plt = _pyplot()
    fig, axs = plt.subplots(1, len(tables), figsize=(4.2 * len(tables), 4.4), squeeze=False)
    for ax, table in zip(axs[0], tables, strict=True):
        rows = table["rows"]
        cases = list(dict.fromkeys(r["scenario"] for r in rows))
        controllers = list(dict.fromkeys(r["controller"] for r in rows))
        width = 0.8 / (2 * len(controllers))
        for j, c in enumerate(controllers):
            ours = [_value(rows, case, c, "thd_percent") for case in cases]
            paper = [_value(rows, case, c, "paper_thd_percent") for case in cases]
            x = np.arange(len(cases)) + (2 * j - len(controllers) + 0.5) * width
            ax.bar(x, ours, width, color=_colour(c), label=f"{c} ours")
            ax.bar(
                x + width, paper, width, color=_colour(c), alpha=0.4, hatch="//", label=f"{c} paper"
            )
        ax.set_xticks(np.arange(len(cases)))
        ax.set_xticklabels(
            [c.replace("table2-", "").replace("-thd", "\n") for c in cases], fontsize=7
        )
        ax.set_ylabel("voltage THD [%]")
        ax.set_title(table["name"])
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axs[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(out / "thd_bars.png", dpi=110)
    plt.close(fig)
    return "thd_bars.png"


def _value(rows, case: str, controller: str, key: str) -> float:
    for r in rows:
        if r["scenario"] == case and r["controller"] == controller and r[key] is not None:
            return r[key]
    return math.nan


def gp_prediction(runs: Runs, out: Path) -> str | None:
    """lrmpc's load current: measured, the GP mean predicted for each step, its band."""
    s = runs.series(Job(paper_tables.FIGURE_SCENARIO, "lrmpc"))
    if not s or "gp_mean" not in s["dgs"]["dg1"]:
        return None
    d = s["dgs"]["dg1"]
    plt = _pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    t = d["t"] * MS
    for i, (ax, name) in enumerate(zip(axs, ("i_od", "i_oq"), strict=True)):
        mu, rad = d["gp_mean"][:, i], d["gp_radius"][:, i]
        ax.plot(t, d["i_o_meas"][:, i], lw=0.8, color="k", label=f"{name} measured")
        ax.plot(t, mu, lw=0.8, color="C1", label="GP mean (predicted for this step)")
        ax.fill_between(
            t, mu - rad, mu + rad, color="C1", alpha=0.3, label="GP band (W-hat_1 radius)"
        )
        _events(ax, s["events"])
        ax.set_ylabel("A")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axs[0].set_title(f"{paper_tables.FIGURE_SCENARIO}: load current and its GP prediction (lrmpc)")
    axs[1].set_xlabel("t [ms]")
    return _save(fig, out, "gp_prediction.png")


def tube_margins(runs: Runs, out: Path) -> str | None:
    """The tightening of v_d and v_q over time, lrmpc (learned W-hat) against rmpc (W)."""
    series = {c: runs.series(Job(paper_tables.FIGURE_SCENARIO, c)) for c in ("lrmpc", "rmpc")}
    if not all(series.values()):
        return None
    plt = _pyplot()
    fig, axs = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    for c, s in series.items():
        d = s["dgs"]["dg1"]
        for ax, row in zip(axs, ("v_d", "v_q"), strict=True):
            if f"margin.{row}" in d:
                ax.plot(d["t"] * MS, d[f"margin.{row}"], lw=0.9, color=_colour(c), label=c)
    for ax, row in zip(axs, ("v_d", "v_q"), strict=True):
        _events(ax, series["lrmpc"]["events"])
        ax.set_ylabel(f"{row} margin [V]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axs[0].set_title("tube margins: how much the tube tightens each voltage constraint")
    axs[1].set_xlabel("t [ms]")
    return _save(fig, out, "tube_margins.png")


def droop_pqf(runs: Runs, controller: str, out: Path) -> str | None:
    """Two-DG droop: filtered P and Q of each DG, the DG and load-bus frequencies."""
    s = runs.series(Job(droop.SCENARIO, controller))
    if not s:
        return None
    plt = _pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    for i, (dg, d) in enumerate(sorted(s["dgs"].items())):
        t = d["t"] * MS
        axs[0].plot(t, d["p_filt"] / 1e3, color=f"C{i}", label=dg)
        axs[1].plot(t, d["q_filt"] / 1e3, color=f"C{i}", label=dg)
        axs[2].plot(t, d["f_hz"], color=f"C{i}", label=f"{dg} droop f")
    for key in s["bus"]:
        if key.endswith(".f_hz"):
            axs[2].plot(
                s["bus"]["bus.t"] * MS, s["bus"][key], "k", lw=0.8, label=key[4:-5] + " (PLL)"
            )
    for ax, label in zip(axs, ("P [kW]", "Q [kvar]", "f [Hz]"), strict=True):
        _events(ax, s["events"])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    axs[0].set_title(f"{droop.SCENARIO} ({controller}): droop powers (10 Hz LPF) and frequency")
    axs[2].set_xlabel("t [ms]")
    return _save(fig, out, "droop_pqf.png")


def rating_sweep(rating: dict[str, Any], out: Path) -> str:
    """THD against the nonlinear load's rating per Table II case; the paper's values as
    dotted lines of the controller's colour."""
    plt = _pyplot()
    cases = rating["cases"]
    cols = min(3, len(cases))
    rows = math.ceil(len(cases) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(4.3 * cols, 3.6 * rows), squeeze=False)
    for ax, case in zip(axs.flat, cases, strict=False):
        for c, curve in case["controllers"].items():
            y = [math.nan if v is None else v for v in curve["thd_percent"]]
            ax.plot(rating["ratings_kva"], y, "o-", color=_colour(c), ms=3, label=c)
            if curve["paper_thd_percent"] is not None:
                ax.axhline(curve["paper_thd_percent"], color=_colour(c), ls=":", lw=1)
        ax.set_title(case["scenario"], fontsize=9)
        ax.set_xlabel("nonlinear load S1 [kVA]")
        ax.set_ylabel("voltage THD [%]")
        ax.grid(alpha=0.3)
    for ax in list(axs.flat)[len(cases) :]:
        ax.set_visible(False)
    axs[0][0].legend(fontsize=7)
    return _save(fig, out, "rating_sweep.png")


def robustness_heatmap(robust: dict[str, Any], out: Path) -> str:
    """THD over (dL, dC) per controller (rows) and dR level (columns); a red frame marks
    a point with constraint violations, the dashed square the design box."""
    plt = _pyplot()
    from matplotlib.patches import Rectangle

    r_levels, l_levels, c_levels = robust["levels"]
    controllers = list(robust["per_controller"])
    fig, axs = plt.subplots(
        len(controllers),
        len(r_levels),
        figsize=(3.8 * len(r_levels) + 1.2, 3.0 * len(controllers)),
        squeeze=False,
        layout="constrained",
    )
    dR, dL, dC = (100 * b for b in robustness.BOX)
    for i, c in enumerate(controllers):
        for j, sr in enumerate(r_levels):
            ax = axs[i][j]
            grid = np.full((len(c_levels), len(l_levels)), np.nan)
            for r in robust["rows"]:
                if r["controller"] != c or r["levels"][0] != sr:
                    continue
                li, ci = l_levels.index(r["levels"][1]), c_levels.index(r["levels"][2])
                if r["thd_percent"] is not None:
                    grid[ci, li] = r["thd_percent"]
                if r["violations"]:
                    ax.add_patch(
                        Rectangle((li - 0.45, ci - 0.45), 0.9, 0.9, fill=False, ec="r", lw=2)
                    )
            img = ax.imshow(
                np.log10(grid), origin="lower", cmap="viridis", vmin=0, vmax=3, aspect="auto"
            )
            for (ci, li), v in np.ndenumerate(grid):
                if np.isfinite(v):
                    ink = "k" if np.log10(v) > 1.8 else "w"
                    ax.text(li, ci, f"{v:.3g}", ha="center", va="center", fontsize=6, color=ink)
            ax.set_xticks(range(len(l_levels)), [f"{s * dL:+.0f}" for s in l_levels], fontsize=7)
            ax.set_yticks(range(len(c_levels)), [f"{s * dC:+.0f}" for s in c_levels], fontsize=7)
            ax.set_xlabel("dL [% of L_f]", fontsize=8)
            ax.set_ylabel("dC [% of C_f]", fontsize=8)
            ax.set_title(f"{c}, dR {sr * dR:+.0f} % R_f", fontsize=9)
            _box_outline(ax, l_levels, c_levels)
    fig.colorbar(img, ax=axs, shrink=0.6, label="log10 voltage THD [%]")
    fig.savefig(out / "robustness_heatmap.png", dpi=110)
    plt.close(fig)
    return "robustness_heatmap.png"


def _box_outline(ax, l_levels, c_levels) -> None:
    """The design box (level +-1 on dL and dC) on the grid's index axes."""
    lo_l, hi_l = np.interp([-1, 1], l_levels, range(len(l_levels)))
    lo_c, hi_c = np.interp([-1, 1], c_levels, range(len(c_levels)))
    ax.plot([lo_l, hi_l, hi_l, lo_l, lo_l], [lo_c, lo_c, hi_c, hi_c, lo_c], "w--", lw=0.8)


def all_figures(runs: Runs, sections: dict[str, Any], out: Path) -> list[str]:
    """Every figure the runs allow, in the report's order."""
    names = [
        dq_voltages(runs, out),
        thd_bars(sections["paper_tables"]["tables"], out),
        gp_prediction(runs, out),
        tube_margins(runs, out),
        droop_pqf(runs, sections["droop"]["figure_controller"], out),
        rating_sweep(sections["rating"], out),
        robustness_heatmap(sections["robustness"], out),
    ]
    return [n for n in names if n]
