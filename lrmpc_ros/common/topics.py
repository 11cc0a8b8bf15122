"""Topic names of the running system (one definition; docs/ros.md tabulates them).

Per-DG topics are relative names resolved in the DG's namespace (``/dg1/measurement``);
:func:`dg_topic` gives the absolute name seen from outside the namespace.
"""

from __future__ import annotations

import re

MEASUREMENT = "measurement"  # relative: /<dg>/measurement
ESTIMATE = "gp_estimate"
COMMAND = "command"
STATUS = "controller_status"
REFERENCE = "reference"
TRUTH = "plant_truth"
BUS_TRUTH = "/plant/bus_truth"  # network scenarios: per bus v_dq, PLL f, abc (blocks)
CLOCK = "/clock"
START = "/plant/start"  # std_msgs/String: the run id
DONE = "/plant/done"
RUN = "/plant/run"  # std_msgs/String, latched: the run id, announced by the orchestrator
DIAGNOSTICS = "/diagnostics"

#: the per-DG topics, in data-flow order
DG_TOPICS = (MEASUREMENT, ESTIMATE, REFERENCE, COMMAND, STATUS, TRUTH)
#: ``/<dg>/<topic>`` of one of DG_TOPICS: group 1 the DG, group 2 the topic
DG_TOPIC_RE = re.compile(r"^/([A-Za-z0-9_]+)/(" + "|".join(DG_TOPICS) + r")$")


def dg_topic(dg: str, name: str) -> str:
    """The absolute name of the per-DG topic ``name`` of ``dg``: ``/dg1/measurement``."""
    return f"/{dg}/{name}"


def split_dg_topic(topic: str) -> tuple[str, str] | None:
    """``/dg1/measurement`` -> ("dg1", "measurement"); None for any other topic."""
    m = DG_TOPIC_RE.match(topic)
    return (m.group(1), m.group(2)) if m else None
