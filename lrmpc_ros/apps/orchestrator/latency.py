"""The command latency of a ROS-mode run in its summary (ROS-free).

The plant times, per DG and step, measurement k handed to DDS -> that DG's command of
step k received (both ends on the plant's clock: two DDS hops, the controller's wait for
its inputs and its compute) and reports the statistics in /plant/done
(``latency.<dg>.{median,p99,max}_us``, ``latency.<dg>.n``). Wall-clock figures, like
``step_time_us``: not part of the ROS-equals-in-process comparison.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

STATS = ("median", "p99", "max")


def add_command_latency(summary: dict[str, Any], done: Mapping[str, str]) -> None:
    """Per DG of ``summary``: ``command_latency_us`` {median, p99, max} [us] and
    ``command_latency_steps`` (steps timed), from the /plant/done values ``done``
    (nothing where the plant reported none)."""
    for dg, d in summary.get("dgs", {}).items():
        stats = {
            s: float(done[f"latency.{dg}.{s}_us"]) for s in STATS if f"latency.{dg}.{s}_us" in done
        }
        if stats:
            d["command_latency_us"] = stats
            d["command_latency_steps"] = int(done.get(f"latency.{dg}.n", 0))


def print_command_latency(summary: dict[str, Any]) -> None:
    for dg, d in summary.get("dgs", {}).items():
        lat = d.get("command_latency_us")
        if lat:
            print(
                f"  {dg}: command latency {lat['median']:.1f}/{lat['p99']:.1f} us "
                f"(median/p99; max {lat['max']:.1f}): measurement published -> command at "
                "the plant"
            )
