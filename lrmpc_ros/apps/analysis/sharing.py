"""Power-sharing metrics of a multi-DG run (summary.json's "sharing" and "network" parts).

Works on a RunRecord of a network scenario (``meta['droop']``, per DG ``p_true``, ``q_true``
(true instantaneous P, Q at each sample), ``f_hz``, and the bus series in ``fine``).

* steady state: the scenario's THD window (it starts at least ``settle_time`` after the last
  event and ends at the end of the run);
* THD of each DG's terminal voltage and of the bus at the actual (droop) fundamental
  frequency (metrics.thd_at_frequency): a window of whole cycles of f_0 is not one of
  59.7 Hz, and the leakage alone would read ~0.6 % THD on a clean sine;
* "after each event": for every interval between switching events (and the start), the mean
  over its last min(100 ms, half the interval), i.e. the settled value before the next event.

Ratios for N = 2 are numbers (P1/P2 against m2/m1, Q1/Q2 against n2/n1); for N > 2 lists of
P1/Pj against mj/m1 (j = 2..N), the same for Q.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lrmpc_ros.common import metrics

AVG_WINDOW_S = 0.1


def _mask(t: np.ndarray, a: float, b: float) -> np.ndarray:
    eps = 1e-9
    return (t >= a - eps) & (t < b - eps)


def _num(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _ratio(a: float, b: float) -> float | None:
    return _num(a / b) if b != 0 else None


def event_intervals(rec, t_end: float) -> list[tuple[str, float, float]]:
    """[(label, t_from, t_to)]: 'start' and one interval after each distinct event time."""
    times: dict[float, list[str]] = {}
    for t, text in rec.events:
        if t > 0:
            times.setdefault(round(float(t), 9), []).append(str(text))
    bounds = [0.0] + sorted(times) + [t_end]
    labels = ["start"] + ["; ".join(times[t]) for t in sorted(times)]
    return [(lab, a, b) for lab, a, b in zip(labels, bounds[:-1], bounds[1:], strict=True) if b > a]


def _averaging_window(a: float, b: float) -> tuple[float, float]:
    w = min(AVG_WINDOW_S, 0.5 * (b - a))
    return b - w, b


def network_summary(rec) -> dict[str, Any]:
    """{"sharing": ..., "power_after_events": {dg: [...]}, "network": {...}} of a run, and
    ``dg_updates``: per DG its THD at the droop frequency (for the DG's summary)."""
    meta = rec.meta
    dgs = list(meta.get("network", {}).get("dgs") or sorted(meta["droop"]))
    window = tuple(meta["thd_window_s"])
    t = rec.dgs[dgs[0]]["t"]
    t_end = float(t[-1] + meta["T_s"]) if t.size else 0.0
    steady = _mask(t, *window)
    f_steady = {g: _mean(rec, g, "f_hz", steady) for g in dgs}
    intervals = event_intervals(rec, t_end)
    droop = meta["droop"]
    return {
        "dg_updates": _thd_at_droop_frequency(rec, dgs, f_steady),
        "sharing": _sharing(rec, dgs, window, steady),
        "power_after_events": {g: _after_events(rec, g, t, intervals) for g in dgs},
        "network": {
            "buses": _buses(rec, float(droop[dgs[0]]["V_base"]), intervals),
            "droop": {g: _droop_brief(droop[g]) for g in dgs},
        },
    }


def _mean(rec, dg: str, key: str, m: np.ndarray) -> float:
    """Mean of ``rec.dgs[dg][key]`` over the steps of ``m`` (NaN where none or no data)."""
    a = rec.dgs[dg].get(key)
    return float(np.mean(a[m])) if a is not None and np.any(m) else math.nan


def _sharing(rec, dgs: list[str], window, steady: np.ndarray) -> dict[str, Any]:
    """Steady-state P, Q of every DG, the ratios P1/Pj, Q1/Qj against the droop gains'
    mj/m1, nj/n1 (eq. droop), and each DG's frequency against its droop line."""
    droop = rec.meta["droop"]
    P = {g: _mean(rec, g, "p_true", steady) for g in dgs}
    Q = {g: _mean(rec, g, "q_true", steady) for g in dgs}
    F = {g: _mean(rec, g, "f_hz", steady) for g in dgs}
    m = {g: float(droop[g]["m_hz_per_w"]) for g in dgs}
    n = {g: float(droop[g]["n_v_per_var"]) for g in dgs}
    g1, others = dgs[0], dgs[1:]
    p_r = [_ratio(P[g1], P[g]) for g in others]
    p_e = [_ratio(m[g], m[g1]) for g in others]
    q_r = [_ratio(Q[g1], Q[g]) for g in others]
    q_e = [_ratio(n[g], n[g1]) for g in others]
    single = len(others) == 1
    sharing: dict[str, Any] = {
        "window_s": [float(window[0]), float(window[1])],
        "p_ratio": p_r[0] if single else p_r,
        "p_ratio_expected": p_e[0] if single else p_e,
        "q_ratio": q_r[0] if single else q_r,
        "q_ratio_expected": q_e[0] if single else q_e,
        "p_ratio_error_percent": _errors_percent(p_r, p_e),
        "q_ratio_error_percent": _errors_percent(q_r, q_e),
        "per_dg": {},
    }
    for g in dgs:
        f_line = float(droop[g]["f_n"]) - m[g] * P[g]
        p_ripple = rec.dgs[g].get("p_true")
        sharing["per_dg"][g] = {
            "p_w": _num(P[g]),
            "q_var": _num(Q[g]),
            "f_hz": _num(F[g]),
            "f_droop_line_hz": _num(f_line),
            "f_minus_droop_line_hz": _num(F[g] - f_line),
            "p_std_w": _num(float(np.std(p_ripple[steady])))
            if p_ripple is not None and steady.any()
            else None,
        }
    return sharing


def _errors_percent(ratios, expected) -> list[float | None]:
    return [
        _num(100.0 * (r / e - 1.0)) if r is not None and e else None
        for r, e in zip(ratios, expected, strict=True)
    ]


def _after_events(rec, dg: str, t: np.ndarray, intervals) -> list[dict[str, Any]]:
    """``dg``'s P, Q, f and v_d* settled before each next event (see the module docstring)."""
    out = []
    for label, a, b in intervals:
        wa, wb = _averaging_window(a, b)
        mm = _mask(t, wa, wb)
        out.append(
            {
                "after": label,
                "t_from_s": float(a),
                "averaged_s": [float(wa), float(wb)],
                "p_w": _num(_mean(rec, dg, "p_true", mm)),
                "q_var": _num(_mean(rec, dg, "q_true", mm)),
                "f_hz": _num(_mean(rec, dg, "f_hz", mm)),
                "v_d_ref_v": _num(
                    float(np.mean(rec.dgs[dg]["r"][mm, 0])) if mm.any() else math.nan
                ),
            }
        )
    return out


def _buses(rec, v_base: float, intervals) -> dict[str, dict[str, Any]]:
    """Per network bus: steady-state voltage (peak and pu of the rated peak
    V_base sqrt(2/3)) and PLL frequency, their extremes, the THD at that frequency, and
    the settled values after each event."""
    meta = rec.meta
    window = tuple(meta["thd_window_s"])
    v_rated = v_base * math.sqrt(2.0 / 3.0)
    tb = rec.fine.get("bus.t")
    buses = {}
    for b in meta.get("network", {}).get("buses", []):
        vm = rec.fine.get(f"bus.{b}.v_mag")
        fb = rec.fine.get(f"bus.{b}.f_hz")
        if vm is None or tb is None:
            continue
        mss = _mask(tb, *window)
        entry: dict[str, Any] = {
            "v_peak_v": _num(float(np.mean(vm[mss]))) if mss.any() else None,
            "v_pu": _num(float(np.mean(vm[mss])) / v_rated) if mss.any() else None,
            "f_hz": _num(float(np.mean(fb[mss]))) if mss.any() else None,
            "v_pu_min": _num(float(np.min(vm)) / v_rated),
            "v_pu_max": _num(float(np.max(vm)) / v_rated),
            "f_hz_min": _num(float(np.min(fb))),
            "f_hz_max": _num(float(np.max(fb))),
            "thd_percent": None,
            "after_events": [],
        }
        key = f"bus.{b}.v_abc"
        if key in rec.fine and entry["f_hz"] is not None:
            per = _thd_phases(rec, key, entry["f_hz"])
            entry["thd_percent"] = _num(float(np.mean(per))) if per is not None else None
        for label, a, bb in intervals:
            wa, wb = _averaging_window(a, bb)
            mm = _mask(tb, wa, wb)
            entry["after_events"].append(
                {
                    "after": label,
                    "v_pu": _num(float(np.mean(vm[mm])) / v_rated) if mm.any() else None,
                    "f_hz": _num(float(np.mean(fb[mm]))) if mm.any() else None,
                }
            )
        buses[b] = entry
    return buses


def _thd_phases(rec, key: str, f_hz: float) -> list[float] | None:
    """THD [%] of each phase of ``rec.fine[key]`` over the THD window at the fundamental
    ``f_hz`` (metrics.thd_at_frequency); None where the window does not fit."""
    meta = rec.meta
    try:
        return [
            metrics.thd_at_frequency(
                rec.fine[key][ph],
                float(meta["fine_dt"]),
                f_hz,
                tuple(meta["thd_window_s"]),
                int(meta["thd_max_order"]),
            )
            for ph in range(3)
        ]
    except ValueError:
        return None


def _thd_at_droop_frequency(rec, dgs: list[str], f_steady: dict[str, float]) -> dict[str, Any]:
    """Per DG the THD of its terminal voltage at its steady droop frequency (replacing the
    summary's THD at f_0, which is kept as ``thd_percent_at_f0``)."""
    out = {}
    if "t" not in rec.fine:
        return out
    for g in dgs:
        key = f"{g}.v_abc"
        if key not in rec.fine or not math.isfinite(f_steady[g]):
            continue
        per = _thd_phases(rec, key, f_steady[g])
        if per is None:
            continue
        out[g] = {
            "thd_percent_at_f0": dict(rec_thd_f0(rec, g)),
            "thd_percent": _num(float(np.mean(per))),
            "thd_phases_percent": [_num(x) for x in per],
            "thd_fundamental_hz": _num(f_steady[g]),
        }
    return out


def _droop_brief(c: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "m",
        "m_unit",
        "n",
        "n_unit",
        "m_hz_per_w",
        "n_v_per_var",
        "f_n",
        "V_n",
        "cutoff_hz",
        "virtual_resistance_pu",
        "virtual_reactance_pu",
    )
    return {k: c[k] for k in keys if k in c}


def rec_thd_f0(rec, dg: str) -> dict[str, Any]:
    """The THD as computed at f_0 (what summarize_dg reports before the update)."""
    meta = rec.meta
    window = tuple(meta["thd_window_s"])
    m = _mask(rec.fine["t"], *window)
    try:
        per = [
            metrics.thd_percent(
                rec.fine[f"{dg}.v_abc"][ph, m],
                float(meta["fine_dt"]),
                float(meta["f0"]),
                int(meta["thd_max_order"]),
            )
            for ph in range(3)
        ]
    except ValueError:
        return {"mean": None}
    return {"mean": _num(float(np.mean(per))), "f0_hz": float(meta["f0"])}
