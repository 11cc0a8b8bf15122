"""``lrmpc-launch --commission``: the controllers' model at their own estimate of the filter.

Before the run, a commissioning run (in-process, the noise seed + 1): lrmpc on the
nominal model with ``mpc.lrmpc_filter_estimate`` on. Its last estimate theta =
(dR/R, dL/L, dC/C) of each DG's filter (control/parameter_estimate.py) becomes that DG's
``mpc.model_dR_rel``, ``model_dL_rel``, ``model_dC_rel`` in the run itself, for mpc,
rmpc and lrmpc alike: the model, its W_2, the robust K, the tube, the ripple input's
gains and the preview's map are then designed at the estimate (docs/preview.md
section 7). The estimate comes from the controller's own measurements; nothing is taken
from the plant's true filter. Measured: lrmpc's THD on the Table II / III rows about
halves, and its tube over the THD window is 0.15-0.23 of rmpc's (README "Results").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import dg_settings
from lrmpc_ros.apps.results.summary import summarize

#: the controller settings that put the model at the filter nominal (1 + theta)
MODEL_KEYS = ("mpc.model_dR_rel", "mpc.model_dL_rel", "mpc.model_dC_rel")
#: the controllers whose model can be moved (pi has no model)
COMMISSIONED = ("mpc", "rmpc", "lrmpc")


def check_commission(controller: str, settings: Mapping[str, Mapping[str, Any]]) -> None:
    """ValueError unless ``controller`` has a model and every DG's model is the nominal
    one (the estimate is relative to the model it was made with)."""
    if controller not in COMMISSIONED:
        raise ValueError(f"--commission: {controller} has no model to commission")
    for dg, s in settings.items():
        moved = [k for k in MODEL_KEYS if float(s["lrmpc"].get(k, 0.0)) != 0.0]
        if moved:
            raise ValueError(
                f"--commission sets the model itself: {dg}'s {', '.join(moved)} must be 0"
            )


def commission(scenario, files: Sequence[Path], seed: int) -> dict[str, dict[str, Any]]:
    """The commissioning run of the module docstring: per DG {'dR_dL_dC': [3 floats],
    'std_if_white': [3 floats], 'seed', 'status'}. ValueError if a DG gets no estimate
    (a scenario of at most ``mpc.lrmpc_filter_estimate_every`` steps) or the run fails."""
    settings = {dg: dg_settings(files, dg, "lrmpc") for dg in scenario.dg_names}
    for dg, s in settings.items():
        s["lrmpc"]["mpc.lrmpc_filter_estimate"] = True
        every = int(s["lrmpc"]["mpc.lrmpc_filter_estimate_every"])
        if scenario.n_steps <= every:  # the first estimate is made at step `every`
            raise ValueError(
                f"--commission: no filter estimate for {dg}: the scenario has "
                f"{scenario.n_steps} steps, the first estimate comes at step {every} "
                "(mpc.lrmpc_filter_estimate_every)"
            )
    rec, timing = run_inprocess(scenario, "lrmpc", seed, settings, progress=False)
    summary = summarize(rec, **timing)
    if summary["status"] != "ok":
        raise ValueError(f"--commission: the commissioning run ended {summary['status']}")
    out = {}
    for dg in scenario.dg_names:
        est = summary["dgs"][dg].get("filter_estimate") or {}
        theta = [float(v) for v in est.get("dR_dL_dC", [])]
        if len(theta) != len(MODEL_KEYS) or not all(map(math.isfinite, theta)):
            raise ValueError(f"--commission: no finite filter estimate for {dg}")
        out[dg] = {
            "dR_dL_dC": theta,
            "std_if_white": [float(v) for v in est["std_if_white"]],
            "seed": int(seed),
            "status": summary["status"],
        }
    return out


def apply_commissioning(settings, estimates: Mapping[str, Mapping[str, Any]]) -> None:
    """Each DG's controller settings at its estimate (``settings`` changed in place)."""
    for dg, est in estimates.items():
        settings[dg]["lrmpc"].update(zip(MODEL_KEYS, est["dR_dL_dC"], strict=True))


def describe(estimates: Mapping[str, Mapping[str, Any]]) -> str:
    """One line per DG: the model the run uses."""
    return "\n".join(
        f"  {dg}: model at dR {100 * a:+.1f} %, dL {100 * b:+.1f} %, dC {100 * c:+.1f} % "
        f"of the nominal filter (commissioning run, seed {e['seed']})"
        for dg, e in estimates.items()
        for a, b, c in [e["dR_dL_dC"]]
    )
