"""The recorded row of one control step of a DG (in-process runner and lrmpc node alike).

Both modes record a step by this one function, so their records (and summaries) agree
field by field: ``ros == inprocess`` bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lrmpc_ros.common.status import status_code

#: the recorded fields that are wall-clock measurements: the only ones that differ between
#: two runs of the same scenario (every other field is bit-identical, in both modes)
TIMING_FIELDS = ("step_time_us", "qp_time_us", "post_step_us")


def controller_row(k: int, t: float, meas, r, out, est_used) -> dict[str, Any]:
    """One step of a DG as recorded (shared with the ROS orchestrator's recorder)."""
    row: dict[str, Any] = {
        "k": k,
        "t": t,
        "x_meas": meas.x,
        "i_o_meas": meas.i_o_dq,
        "r": r,
        "u": out.u,
        "status": status_code(out.status),
        "step_time_us": out.step_time_us,
        "qp_time_us": out.qp_time_us,
        "qp_iterations": out.qp_iterations,
        "missed": 0.0,
        # the realised disturbance of the last period inside the tube's W (NaN: undefined)
        "w_inside": float(out.extra.get("w_inside", np.nan)),
    }
    if "post_step_us" in out.extra:  # the bookkeeping after the command (finish_step)
        row["post_step_us"] = out.extra["post_step_us"]
    for name, v in out.margins.items():
        row[f"margin.{name}"] = v
    if "w1_inside" in out.extra:  # lrmpc: the realised error of step k-2 inside W-hat_1
        row["w1_inside"] = out.extra["w1_inside"]
    if "design_w" in out.extra:  # lrmpc: 1.0 on a step that used rmpc's design W (not learned)
        row["design_w"] = out.extra["design_w"]
    if "w2_previewed" in out.extra:  # lrmpc_w2 periodic: 1.0 on a step that previewed w_2
        row["w2_previewed"] = out.extra["w2_previewed"]
    if "u_harmonic" in out.extra:  # the learned ripple input inside u (harmonic_compensation)
        row["u_harmonic"] = out.extra["u_harmonic"]
    if "filter_theta" in out.extra:  # lrmpc_filter_estimate: (dR/R, dL/L, dC/C), its std
        row["filter_theta"] = out.extra["filter_theta"]
        row["filter_std"] = out.extra["filter_std"]
    if est_used is not None:
        row["gp_mean"] = est_used.mean[0]
        row["gp_radius"] = est_used.radius[0]
    else:
        row["gp_mean"] = np.full(2, np.nan)
        row["gp_radius"] = np.full(2, np.nan)
    return row
