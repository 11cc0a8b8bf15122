"""What went wrong in a run, in numbers: the dq voltage ripple and a failure-mode line.

The summary gives THD, offset and fallbacks; a formulation that fails (the paper's
literal cost, x~_0 = x_t) fails by an offset, by fallbacks or by an oscillation, and the
oscillation's frequency tells which: 360 Hz in dq is the 5th/7th harmonic the load
injects, anything else is the loop's own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lrmpc_ros.apps.results.record import RunRecord
from lrmpc_ros.common.metrics import passive_filter_thd

#: an offset or ripple below this is tracking, not a failure [V]
OFFSET_NOTICE_V = 1.0


def passive_thd(rec: RunRecord, dg: str, filt: tuple[float, float, float]) -> float | None:
    """THD [%] of the bare LC filter ``filt`` = (R_f, L_f, C_f) (the true one) with this
    run's load current, over the THD window (:func:`passive_filter_thd`); None without
    the fine waveforms or a whole window."""
    f = rec.fine
    v, i = f.get(f"{dg}.v_abc"), f.get(f"{dg}.i_o_abc")
    if v is None or i is None:
        return None
    meta = rec.meta
    try:
        r = passive_filter_thd(
            v,
            i,
            float(meta["fine_dt"]),
            float(meta["f0"]),
            tuple(meta["thd_window_s"]),
            filt,
            int(meta["thd_max_order"]),
        )
    except ValueError:
        return None
    return r.mean if math.isfinite(r.mean) else None


def dq_ripple(rec: RunRecord, dg: str) -> dict[str, float | None]:
    """The ripple of the true v_d about its own mean over the THD window: rms [V], the
    frequency of its largest DFT line [Hz] (resolution 1 / window) and whether that line
    is one the load injects (a multiple of 6 f_0: the 6k +- 1 harmonics in dq)."""
    d = rec.dgs[dg]
    t = d["t"]
    w0, w1 = rec.meta["thd_window_s"]
    m = (t >= w0 - 1e-9) & (t < w1 - 1e-9)
    x = d.get("x_true", d["x_meas"])
    e = x[m, 0] - d["r"][m, 0]
    if e.size < 4 or not np.all(np.isfinite(e)):
        return {"v_d_ripple_rms_v": None, "v_d_ripple_hz": None, "ripple_from_load": None}
    e = e - np.mean(e)
    spectrum = np.abs(np.fft.rfft(e))
    freqs = np.fft.rfftfreq(e.size, float(rec.meta["T_s"]))
    peak = int(np.argmax(spectrum[1:])) + 1
    f_peak = float(freqs[peak])
    six_f0 = 6.0 * float(rec.meta["f0"])
    resolution = 1.0 / (w1 - w0)
    harmonic = abs(f_peak - six_f0 * round(f_peak / six_f0)) <= resolution and f_peak > 0.5 * six_f0
    return {
        "v_d_ripple_rms_v": float(np.sqrt(np.mean(e**2))),
        "v_d_ripple_hz": f_peak,
        "ripple_from_load": bool(harmonic),
    }


def failure_mode(dg_summary: dict[str, Any], ripple: dict[str, Any]) -> str:
    """One line: fallbacks by kind, violations, the v_d offset and an oscillation of the
    loop's own (a ripple not at the load's frequencies), or "none"."""
    parts = []
    counts = dg_summary.get("status_counts", {})
    fallbacks = {k: v for k, v in counts.items() if k not in ("optimal", "missed") and v}
    if fallbacks:
        kinds = ", ".join(f"{k} {v}" for k, v in fallbacks.items())
        parts.append(f"{sum(fallbacks.values())} fallbacks ({kinds})")
    if dg_summary.get("constraint_violations"):
        parts.append(f"{dg_summary['constraint_violations']} constraint violations")
    offset = dg_summary.get("v_d_mean_error")
    if offset is not None and abs(offset) >= OFFSET_NOTICE_V:
        parts.append(f"v_d offset {offset:+.1f} V")
    rms, hz = ripple.get("v_d_ripple_rms_v"), ripple.get("v_d_ripple_hz")
    if rms is not None and rms >= OFFSET_NOTICE_V and ripple.get("ripple_from_load") is False:
        parts.append(f"oscillation at {hz:.0f} Hz ({rms:.1f} V rms on v_d)")
    thd = dg_summary.get("thd_percent")
    if thd is None or not math.isfinite(thd):
        parts.append("no THD (diverged)")
    return "; ".join(parts) if parts else "none"
