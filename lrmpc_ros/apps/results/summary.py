"""summary.json from a RunRecord: THD, tracking errors, fallbacks, timing, tube margins,
the disturbance coverage and the run's health status.

One function for every mode (in-process, ROS, from a rosbag2), so their summaries are
comparable field by field.

Run status. A run that completed is classified from its record (never from wall-clock
fields, so ROS and in-process agree):

* ``"unstable"``: a DG's true state is non-finite, or outside its constraint set X for
  ``UNSTABLE_VIOLATION_RUN`` consecutive steps or more than ``UNSTABLE_VIOLATION_FRACTION``
  of the steps (persistently), or its voltage error grows over the THD window (the peak
  of |v - r| in the second half more than ``GROWTH_RATIO`` times the first half's and
  above ``GROWTH_FLOOR_PU`` of |r|);
* ``"degraded"``: otherwise, any step outside X, or fallbacks on more than
  ``DEGRADED_FALLBACK_FRACTION`` of the steps;
* ``"ok"``: none of these.

``status_reasons`` says which rule fired, per DG. A run that did not complete keeps the
status its runner gives it (``"interrupted"``, ``"failed"``, ...). :data:`EXIT_CODES` is
the one table lrmpc-launch turns a status into its exit code with.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lrmpc_ros.apps.analysis.sharing import network_summary
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.common import metrics
from lrmpc_ros.common.status import STATUS_CODES, is_fallback_code

#: health thresholds of a completed run (module docstring)
UNSTABLE_VIOLATION_RUN = 20  # consecutive steps outside X (5 ms at 4 kHz)
UNSTABLE_VIOLATION_FRACTION = 0.05
GROWTH_RATIO = 2.0
GROWTH_FLOOR_PU = 0.05
DEGRADED_FALLBACK_FRACTION = 0.02

#: exit code of lrmpc-launch per run status; a status not listed (a run that failed) exits 1
EXIT_CODES = {"ok": 0, "degraded": 3, "unstable": 4, "interrupted": 130}


_SEVERITY = {"ok": 0, "degraded": 1, "unstable": 2}


def exit_code(status: str) -> int:
    """lrmpc-launch's exit code for a run of ``status`` (:data:`EXIT_CODES`)."""
    return EXIT_CODES.get(status, 1)


def _stats_us(a: np.ndarray) -> dict[str, float]:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(np.max(a)),
    }


def _finite(v: float) -> float | None:
    """JSON has no NaN: None stands for 'not available'."""
    return float(v) if v is not None and math.isfinite(v) else None


def _window_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    eps = 1e-9
    return (t >= window[0] - eps) & (t < window[1] - eps)


def summarize_dg(rec: RunRecord, dg: str) -> dict[str, Any]:
    meta = rec.meta
    d = rec.dgs[dg]
    window = tuple(meta["thd_window_s"])
    f0 = float(meta["f0"])
    thd = math.nan
    thd_phases: list[float | None] = []
    key = f"{dg}.v_abc"
    if key in rec.fine and "t" in rec.fine:
        t_f = rec.fine["t"]
        v_abc = rec.fine[key]
        m = _window_mask(t_f, window)
        dt = float(meta["fine_dt"])
        per_phase = [
            metrics.thd_percent(v_abc[ph, m], dt, f0, max_order=int(meta["thd_max_order"]))
            for ph in range(3)
        ]
        thd = float(np.mean(per_phase))
        thd_phases = [_finite(x) for x in per_phase]

    t = d["t"]
    m = _window_mask(t, window)
    x_true = d.get("x_true", d["x_meas"])
    r = d["r"]
    e_d = x_true[m, 0] - r[m, 0]
    e_q = x_true[m, 1] - r[m, 1]
    status = d["status"]
    fallbacks = int(sum(is_fallback_code(s) for s in status))
    by_status = {name: int(np.sum(status == code)) for name, code in STATUS_CODES.items()}
    viol = d.get("violation")
    T_s_us = 1e6 * float(meta["T_s"])
    out: dict[str, Any] = {
        "thd_percent": _finite(thd),
        "thd_phases_percent": thd_phases,
        "thd_window_s": [float(window[0]), float(window[1])],
        "v_d_rms_error": _finite(float(np.sqrt(np.mean(e_d**2))) if e_d.size else math.nan),
        "v_q_rms_error": _finite(float(np.sqrt(np.mean(e_q**2))) if e_q.size else math.nan),
        "v_d_mean_error": _finite(float(np.mean(e_d)) if e_d.size else math.nan),
        "constraint_violations": int(np.sum(viol)) if viol is not None else 0,
        "fallbacks": fallbacks,
        "status_counts": by_status,
        "missed_steps": int(np.sum(d["missed"])) if "missed" in d else 0,
        # wall-clock timings of the controller (never bit-identical between runs): the
        # step to its command, the QP solver's part, steps whose command came later than
        # T_s; the bookkeeping after the command, steps whose two parts exceeded T_s
        "step_time_us": _stats_us(d["step_time_us"]),
        "qp_time_us": _stats_us(d.get("qp_time_us", np.full(0, np.nan))),
        "deadline_misses": int(np.sum(d["step_time_us"] > T_s_us)),
    }
    if "post_step_us" in d:
        out["post_step_us"] = _stats_us(d["post_step_us"])
        out["period_overruns"] = int(np.sum(d["step_time_us"] + d["post_step_us"] > T_s_us))
    tube = {}
    for k in sorted(d):
        if k.startswith("margin."):
            a = d[k][np.isfinite(d[k])]
            steady = d[k][m][np.isfinite(d[k][m])]  # over the THD window (steady state)
            if a.size:
                tube[k[len("margin.") :]] = {
                    "mean": float(np.mean(a)),
                    "min": float(np.min(a)),
                    "max": float(np.max(a)),
                    "mean_thd_window": float(np.mean(steady)) if steady.size else None,
                }
    out["tube"] = tube
    out["w_coverage"] = _coverage(d.get("w_inside"))
    if "w1_inside" in d:  # lrmpc: share of steps whose load-current error lay inside W-hat_1
        out["w1_coverage"] = _coverage(d["w1_inside"])
    if "design_w" in d:  # lrmpc: share of steps on rmpc's design W (before the sets are learned)
        out["design_w_share"] = _share(d["design_w"])
        # w_inside of step k scores the period k-1 -> k against the set of step k-1
        on_design = d["design_w"][:-1] == 1.0
        w_next = np.asarray(d["w_inside"], dtype=float)[1:]
        out["w_coverage_learned"] = _coverage(w_next[~on_design])
        out["w_coverage_design"] = _coverage(w_next[on_design])
    if "w2_previewed" in d:  # lrmpc_w2 periodic: share of the steps that previewed w_2
        out["w2_preview_share"] = _share(d["w2_previewed"])
    if "filter_theta" in d:  # mpc.lrmpc_filter_estimate: the last estimate of the filter
        theta, std = (
            np.asarray(d[key], dtype=float)[-1].tolist() for key in ("filter_theta", "filter_std")
        )
        # std: the posterior spread if the model error were white; it is not (docs/preview.md)
        out["filter_estimate"] = {"dR_dL_dC": theta, "std_if_white": std}
    if "u_harmonic" in d:  # the learned ripple input (mpc.harmonic_compensation), |u_h| [V]
        mag = np.hypot(d["u_harmonic"][:, 0], d["u_harmonic"][:, 1])
        out["harmonic_input_v"] = {
            "max": float(np.max(mag)),
            "mean_thd_window": float(np.mean(mag[m])) if np.any(m) else None,
        }
    return out


def _share(flags: np.ndarray | None) -> float | None:
    """Mean of a per-step 0/1 flag over the steps where it is defined (NaN left out);
    None without any such step."""
    if flags is None:
        return None
    a = np.asarray(flags, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.mean(a)) if a.size else None


def _coverage(w_inside: np.ndarray | None) -> float | None:
    """Fraction of the steps whose realised disturbance was inside the tube's set W
    (steps where it is not defined, NaN, left out); None without any such step."""
    return _share(w_inside)


def _longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of consecutive True entries."""
    best = run = 0
    for f in np.asarray(flags, dtype=bool):
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def dg_health(rec: RunRecord, dg: str, summary_dg: dict[str, Any]) -> tuple[str, list[str]]:
    """("ok" | "degraded" | "unstable", reasons) of one DG (module docstring)."""
    d = rec.dgs[dg]
    n = len(d["t"])
    x = np.asarray(d.get("x_true", d["x_meas"]), dtype=float)
    unstable, degraded = [], []
    if not np.isfinite(x).all():
        unstable.append("non-finite state")
    viol = np.asarray(d.get("violation", np.zeros(n)), dtype=bool)
    n_viol, longest = int(viol.sum()), _longest_run(viol)
    if longest >= UNSTABLE_VIOLATION_RUN or n_viol > UNSTABLE_VIOLATION_FRACTION * n:
        unstable.append(
            f"state outside X on {n_viol} of {n} steps (longest run {longest} steps; "
            f"unstable from {UNSTABLE_VIOLATION_RUN} in a row or "
            f"{100 * UNSTABLE_VIOLATION_FRACTION:g} %)"
        )
    elif n_viol:
        degraded.append(f"state outside X on {n_viol} of {n} steps")
    growth = _voltage_growth(rec, d)
    if growth is not None:
        unstable.append(growth)
    fb = summary_dg["fallbacks"]
    if fb > DEGRADED_FALLBACK_FRACTION * n:
        degraded.append(
            f"fallbacks on {fb} of {n} steps (more than {100 * DEGRADED_FALLBACK_FRACTION:g} %)"
        )
    if unstable:
        return "unstable", unstable + degraded
    return ("degraded", degraded) if degraded else ("ok", [])


def _voltage_growth(rec: RunRecord, d: dict[str, np.ndarray]) -> str | None:
    """The reason text if the peak voltage error grows over the THD window, else None."""
    m = _window_mask(d["t"], tuple(rec.meta["thd_window_s"]))
    x = np.asarray(d.get("x_true", d["x_meas"]), dtype=float)[m]
    r = np.asarray(d["r"], dtype=float)[m]
    if len(x) < 4:
        return None
    e = np.hypot(x[:, 0] - r[:, 0], x[:, 1] - r[:, 1])
    half = len(e) // 2
    first, second = float(np.max(e[:half])), float(np.max(e[half:]))
    floor = GROWTH_FLOOR_PU * float(np.mean(np.hypot(r[:, 0], r[:, 1])))
    if second > GROWTH_RATIO * first and second > floor:
        return (
            f"voltage error grows over the THD window: peak |v - r| {first:.1f} V, then "
            f"{second:.1f} V"
        )
    return None


def summarize(rec: RunRecord, status: str = "ok", **timing: float) -> dict[str, Any]:
    """summary.json of ``rec``; ``status`` is the runner's: "ok" (the run completed) is
    replaced by the health classification (module docstring), any other is kept."""
    meta = rec.meta
    n_steps = int(max(len(d["t"]) for d in rec.dgs.values())) if rec.dgs else 0
    s: dict[str, Any] = {
        "scenario": meta["scenario"],
        "controller": meta["controller"],
        "mode": meta["mode"],
        "status": status,
        "seed": int(meta["seed"]),
        "sim_time_s": n_steps * float(meta["T_s"]),
        "steps": n_steps,
    }
    s.update({k: float(v) for k, v in timing.items()})
    if "wall_time_s" in s and n_steps:
        s["wall_per_step_ms"] = 1e3 * s["wall_time_s"] / n_steps
        s["real_time_factor"] = s["sim_time_s"] / s["wall_time_s"] if s["wall_time_s"] > 0 else None
    s["dgs"] = {dg: summarize_dg(rec, dg) for dg in sorted(rec.dgs)}
    s["status_reasons"] = {}
    if status == "ok":
        worst = "ok"
        for dg, sd in s["dgs"].items():
            health, reasons = dg_health(rec, dg, sd)
            if reasons:
                s["status_reasons"][dg] = reasons
            if _SEVERITY[health] > _SEVERITY[worst]:
                worst = health
        s["status"] = worst
    if "droop" in meta:  # multi-DG network run: power sharing, per-event powers, load bus
        net = network_summary(rec)
        for dg, extra in net.pop("dg_updates").items():  # THD at the droop frequency
            s["dgs"][dg].update(extra)
        s.update(net)
    return s
