"""summary.json from a RunRecord: THD, tracking errors, fallbacks, timing, tube margins.

One function for every mode (in-process, ROS, from a rosbag2), so their summaries are
comparable field by field.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lrmpc_ros.apps.analysis.sharing import network_summary
from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.common import metrics
from lrmpc_ros.common.status import STATUS_CODES, is_fallback_code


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
        # wall-clock timings of the controller (never bit-identical between runs):
        # the whole step, the QP solver's part, and steps whose compute exceeded T_s
        "step_time_us": _stats_us(d["step_time_us"]),
        "qp_time_us": _stats_us(d.get("qp_time_us", np.full(0, np.nan))),
        "deadline_misses": int(np.sum(d["step_time_us"] > 1e6 * float(meta["T_s"]))),
    }
    tube = {}
    for k in sorted(d):
        if k.startswith("margin."):
            a = d[k][np.isfinite(d[k])]
            if a.size:
                tube[k[len("margin.") :]] = {
                    "mean": float(np.mean(a)),
                    "min": float(np.min(a)),
                    "max": float(np.max(a)),
                }
    out["tube"] = tube
    if "w1_inside" in d:  # lrmpc: share of steps whose load-current error lay inside W-hat_1
        out["w1_coverage"] = _finite(float(np.nanmean(d["w1_inside"])))
    return out


def summarize(rec: RunRecord, status: str = "ok", **timing: float) -> dict[str, Any]:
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
    if "droop" in meta:  # multi-DG network run: power sharing, per-event powers, load bus
        net = network_summary(rec)
        for dg, extra in net.pop("dg_updates").items():  # THD at the droop frequency
            s["dgs"][dg].update(extra)
        s.update(net)
    return s
