"""The tube with the model error previewed (docs/preview.md section 8; opt-in overlays).

Per single-DG scenario, in one run each at the nominal model: lrmpc with
``mpc.lrmpc_w2: periodic`` (config/lrmpc_w2_periodic.yaml) against the shipped rmpc,
and both with the ripple envelope as well (config/lrmpc_ripple_envelope.yaml: rmpc's
design W_2 sized for the harmonic loads' ripple, so that the steps lrmpc spends on it
before its learned sets exist are covered too). :func:`results` gives lrmpc's mean v_d
tightening against rmpc's with both w_coverage and THD
(:func:`~lrmpc_ros.apps.reproduce.commissioned.tube_against`).
"""

from __future__ import annotations

from typing import Any

from lrmpc_ros.apps.reproduce.commissioned import scenarios, tube_against
from lrmpc_ros.apps.reproduce.jobs import Job
from lrmpc_ros.apps.reproduce.runs import Runs
from lrmpc_ros.common.config_paths import config_dir
from lrmpc_ros.common.params_file import node_parameters


def overlay(name: str) -> tuple[tuple[str, Any], ...]:
    """The lrmpc parameters the overlay params file config/``name`` sets, as overrides."""
    return tuple(sorted(node_parameters(config_dir() / name, "lrmpc", "/dg1").items()))


PREVIEW = overlay("lrmpc_w2_periodic.yaml")
ENVELOPE = overlay("lrmpc_ripple_envelope.yaml")
#: (label, lrmpc's overrides, rmpc's overrides); the report's acceptance line checks the last
SETTINGS = (
    ("w_2 previewed", PREVIEW, ()),
    ("w_2 previewed, ripple envelope", tuple(sorted(PREVIEW + ENVELOPE)), ENVELOPE),
)


def _pair(scenario: str, lrmpc_overrides, rmpc_overrides) -> tuple[Job, Job]:
    return (
        Job(scenario, "lrmpc", overrides=tuple(sorted(lrmpc_overrides))),
        Job(scenario, "rmpc", overrides=tuple(sorted(rmpc_overrides))),
    )


def jobs(quick: bool) -> list[Job]:
    return [j for s in scenarios(quick) for _, a, b in SETTINGS for j in _pair(s, a, b)]


def results(runs: Runs, quick: bool) -> dict[str, Any]:
    rows = []
    for s in scenarios(quick):
        row: dict[str, Any] = {"scenario": s}
        for label, a, b in SETTINGS:
            row[label] = tube_against(runs, *_pair(s, a, b))
        rows.append(row)
    return {"settings": [label for label, _, _ in SETTINGS], "rows": rows}
