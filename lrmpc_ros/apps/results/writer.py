"""report.md and PNG figures from a RunRecord and its summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lrmpc_ros.apps.results.record import RunRecord


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _mark_events(ax, events) -> None:
    for t, _ in events:
        ax.axvline(t * 1e3, color="0.5", lw=0.8, ls="--")


def figures(rec: RunRecord, out: Path) -> list[str]:
    plt = _plt()
    names: list[str] = []
    ms = 1e3
    for dg, d in sorted(rec.dgs.items()):
        t = d["t"] * ms
        x = d.get("x_true", d["x_meas"])

        fig, axs = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
        axs[0].plot(t, x[:, 0], label="v_d")
        axs[0].plot(t, d["r"][:, 0], "k--", lw=0.8, label="v_d*")
        axs[1].plot(t, x[:, 1], label="v_q", color="C1")
        axs[1].plot(t, d["r"][:, 1], "k--", lw=0.8, label="v_q*")
        for ax, unit in zip(axs, ("V", "V"), strict=False):
            _mark_events(ax, rec.events)
            ax.set_ylabel(unit)
            ax.legend(loc="lower right")
            ax.grid(alpha=0.3)
        axs[0].set_title(f"{dg}: capacitor voltage in dq ({rec.meta['controller']})")
        axs[1].set_xlabel("t [ms]")
        names.append(_save(fig, out, f"{dg}_v_dq.png"))

        key = f"{dg}.v_abc"
        if key in rec.fine:
            fig, ax = plt.subplots(figsize=(9, 3.5))
            tf = rec.fine["t"] * ms
            for ph, lab in enumerate("abc"):
                ax.plot(tf, rec.fine[key][ph], lw=0.7, label=f"v_{lab}")
            _mark_events(ax, rec.events)
            w = rec.meta["thd_window_s"]
            ax.axvspan(w[0] * ms, w[1] * ms, color="C2", alpha=0.08, label="THD window")
            ax.set_xlabel("t [ms]")
            ax.set_ylabel("V")
            ax.set_title(f"{dg}: terminal voltage, abc")
            ax.legend(loc="lower right", ncol=4)
            names.append(_save(fig, out, f"{dg}_v_abc.png"))

        fig, axs = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
        for i, lab in enumerate(("i_od", "i_oq")):
            ax = axs[i]
            ax.plot(t, d["i_o_meas"][:, i], lw=0.8, label=f"{lab} measured")
            if "gp_mean" in d and np.any(np.isfinite(d["gp_mean"][:, i])):
                mu = d["gp_mean"][:, i]
                rad = d["gp_radius"][:, i]
                ax.plot(t, mu, lw=0.8, label="GP mean (predicted for this step)")
                ax.fill_between(t, mu - rad, mu + rad, alpha=0.3, color="C1", label="95 % band")
            _mark_events(ax, rec.events)
            ax.set_ylabel("A")
            ax.grid(alpha=0.3)
            ax.legend(loc="lower right")
        axs[0].set_title(f"{dg}: load current and its GP prediction")
        axs[1].set_xlabel("t [ms]")
        names.append(_save(fig, out, f"{dg}_load_current_gp.png"))

        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.plot(t, d["u"][:, 0], label="u_d")
        ax.plot(t, d["u"][:, 1], label="u_q")
        _mark_events(ax, rec.events)
        ax.set_xlabel("t [ms]")
        ax.set_ylabel("V")
        ax.set_title(f"{dg}: control input (inverter voltage)")
        ax.legend()
        ax.grid(alpha=0.3)
        names.append(_save(fig, out, f"{dg}_control_input.png"))

        margins = sorted(k for k in d if k.startswith("margin."))
        if margins:
            fig, ax = plt.subplots(figsize=(9, 3.5))
            for k in margins:
                ax.plot(t, d[k], lw=0.9, label=k[len("margin.") :])
            _mark_events(ax, rec.events)
            ax.set_xlabel("t [ms]")
            ax.set_ylabel("tightening [V or A]")
            ax.set_title(f"{dg}: tube margins (how much S shrinks each constraint)")
            ax.legend(fontsize=7, ncol=2)
            ax.grid(alpha=0.3)
            names.append(_save(fig, out, f"{dg}_tube_margins.png"))
    if "droop" in rec.meta:
        names += droop_figures(rec, out)
    return names


def droop_figures(rec: RunRecord, out: Path) -> list[str]:
    """Multi-DG runs: instantaneous and filtered P, Q of every DG (paper Fig. Droop) and the
    load-bus voltage and frequency with the DG frequencies (paper Fig. VF)."""
    plt = _plt()
    ms = 1e3
    dgs = rec.meta.get("network", {}).get("dgs") or sorted(rec.dgs)
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, dg in enumerate(dgs):
        d = rec.dgs[dg]
        t = d["t"] * ms
        for ax, inst, filt, unit in ((axs[0], "p", "p_filt", 1e3), (axs[1], "q", "q_filt", 1e3)):
            if inst in d:
                ax.plot(t, d[inst] / unit, lw=0.5, alpha=0.45, color=f"C{i}")
            if filt in d:
                ax.plot(t, d[filt] / unit, lw=1.4, color=f"C{i}", label=f"{dg} (10 Hz LPF)")
    for ax, lab in zip(axs, ("P [kW]", "Q [kvar]"), strict=True):
        _mark_events(ax, rec.events)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    axs[0].set_title("instantaneous (thin) and filtered (thick) powers of the DGs")
    axs[1].set_xlabel("t [ms]")
    names = [_save(fig, out, "droop_powers.png")]
    buses = rec.meta.get("network", {}).get("buses", [])
    if buses and "bus.t" in rec.fine:
        tb = rec.fine["bus.t"] * ms
        fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        v_rated = float(rec.meta["droop"][dgs[0]]["V_base"]) * np.sqrt(2.0 / 3.0)
        for b in buses:
            axs[0].plot(tb, rec.fine[f"bus.{b}.v_mag"] / v_rated, lw=0.9, label=f"{b} |v|")
            axs[1].plot(tb, rec.fine[f"bus.{b}.f_hz"], lw=1.2, label=f"{b} (PLL)")
        for i, dg in enumerate(dgs):
            axs[1].plot(
                rec.dgs[dg]["t"] * ms,
                rec.dgs[dg]["f_hz"],
                lw=0.8,
                ls="--",
                color=f"C{i + 1}",
                label=f"{dg} droop f",
            )
        axs[0].set_ylabel("voltage [pu]")
        axs[1].set_ylabel("frequency [Hz]")
        for ax in axs:
            _mark_events(ax, rec.events)
            ax.grid(alpha=0.3)
            ax.legend(loc="lower left", fontsize=8)
        axs[0].set_title("load-bus voltage and frequency")
        axs[1].set_xlabel("t [ms]")
        names.append(_save(fig, out, "load_bus_voltage_frequency.png"))
    return names


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return name


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def write_report(rec: RunRecord, summary: dict[str, Any], out: Path, figs: list[str]) -> Path:
    lines = [
        f"# {summary['scenario']} / {summary['controller']} ({summary['mode']})",
        "",
        f"status **{summary['status']}**, seed {summary['seed']}, {summary['steps']} steps "
        f"= {summary['sim_time_s']:.3f} s simulated",
    ]
    if "wall_time_s" in summary:
        lines.append(
            f"wall time (stepping) {summary['wall_time_s']:.3f} s, "
            f"{summary.get('wall_per_step_ms', float('nan')):.3f} ms per step, "
            f"real-time factor {_fmt(summary.get('real_time_factor'), 2)}"
        )
    lines += ["", "## Events", ""]
    lines += [f"- {t * 1e3:.2f} ms: {text}" for t, text in rec.events] or ["- none"]
    lines += [
        "",
        "## Per DG",
        "",
        "| DG | THD % | v_d rms err [V] | v_q rms err [V] | fallbacks | violations | missed "
        "| step us median / p99 / max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for dg, s in summary["dgs"].items():
        st = s["step_time_us"]
        lines.append(
            f"| {dg} | {_fmt(s['thd_percent'])} | {_fmt(s['v_d_rms_error'])} | "
            f"{_fmt(s['v_q_rms_error'])} | {s['fallbacks']} | {s['constraint_violations']} | "
            f"{s['missed_steps']} | {_fmt(st['median'], 1)} / {_fmt(st['p99'], 1)} / "
            f"{_fmt(st['max'], 1)} |"
        )
    for dg, s in summary["dgs"].items():
        if s["tube"]:
            lines += [
                "",
                f"### {dg}: tube margins (tightening of each constraint)",
                "",
                "| constraint | mean | min | max |",
                "|---|---|---|---|",
            ]
            for k, v in s["tube"].items():
                lines.append(f"| {k} | {v['mean']:.3f} | {v['min']:.3f} | {v['max']:.3f} |")
    lines += _sharing_lines(summary)
    lines += [
        "",
        f"THD window: {summary['dgs'][next(iter(summary['dgs']))]['thd_window_s']} s"
        if summary["dgs"]
        else "",
        "",
        "## Figures",
        "",
    ]
    lines += [f"![{f}]({f})" for f in figs]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _sharing_lines(summary: dict[str, Any]) -> list[str]:
    """Multi-DG runs: the power-sharing table (steady state after the last event)."""
    sh = summary.get("sharing")
    if not sh:
        return []

    def fl(v, nd=4):
        if isinstance(v, list):
            return ", ".join(_fmt(x, nd) for x in v)
        return _fmt(v, nd)

    lines = [
        "",
        f"## Power sharing (steady state {sh['window_s']} s)",
        "",
        f"- P ratio {fl(sh['p_ratio'])} (expected m2/m1 {fl(sh['p_ratio_expected'])})",
        f"- Q ratio {fl(sh['q_ratio'])} (expected n2/n1 {fl(sh['q_ratio_expected'])})",
        "",
        "| DG | P [kW] | Q [kvar] | f [Hz] | f - droop line [Hz] |",
        "|---|---|---|---|---|",
    ]
    for dg, v in sh["per_dg"].items():
        lines.append(
            f"| {dg} | {_fmt(v['p_w'] / 1e3 if v['p_w'] is not None else None, 1)} | "
            f"{_fmt(v['q_var'] / 1e3 if v['q_var'] is not None else None, 1)} | "
            f"{_fmt(v['f_hz'], 4)} | {_fmt(v['f_minus_droop_line_hz'], 5)} |"
        )
    for b, v in summary.get("network", {}).get("buses", {}).items():
        lines.append("")
        lines.append(
            f"Load bus {b}: {_fmt(v['v_pu'], 4)} pu, {_fmt(v['f_hz'], 4)} Hz, voltage THD "
            f"{_fmt(v['thd_percent'], 2)} % "
            f"(range {_fmt(v['v_pu_min'], 3)}..{_fmt(v['v_pu_max'], 3)} "
            f"pu, {_fmt(v['f_hz_min'], 3)}..{_fmt(v['f_hz_max'], 3)} Hz)"
        )
    return lines
