"""The controller's per-step join: step k is computed once its inputs are in (ROS-free).

Step k of a DG's controller needs the measurement of k (from the plant), the GP estimate
FOR k (published by the estimator during k-1, from which the controller builds W-hat(k);
there is none at k = 0) and, under droop, the droop node's reference OF k (v*, omega, f).
They arrive in any order. :class:`StepJoin` takes each arrival as an event, with the
time passed in (it never reads a clock), and answers with the steps that are ready, in
order, each as a :class:`ReadyStep`:

* a step is ready as soon as its measurement and every awaited input are in;
* otherwise it waits, and is released incomplete (``timed_out``) once ``timeout_s`` has
  passed since its measurement arrived (:meth:`StepJoin.on_tick`), or at once when the
  measurement of a later step arrives (the plant has moved on without it);
* an estimate or reference for a step already released is late, a measurement of a step
  already released or waiting is stale: counted and dropped. Inputs for later steps are
  kept until their step; those of earlier steps are dropped at each release;
* an input more than ``window`` steps ahead of the step expected next is refused
  (``future_steps``): one message for step k+1000 neither moves the controller ahead nor
  fills its memory. A measurement stream that really is further on is followed once a
  second measurement continues it (:class:`~lrmpc_ros.common.bounds.StepWindow`).

``counts`` holds ``estimate_timeouts`` (steps released incomplete), ``reference_timeouts``
(steps released without their droop reference, when one is awaited), ``late_estimates``,
``late_references``, ``stale_measurements`` and ``future_steps``; the node reports them on
/diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from lrmpc_ros.common.bounds import FUTURE, STALE, StepWindow
from lrmpc_ros.common.signals import DroopReference, Measurement

COUNTERS = (
    "estimate_timeouts",
    "late_estimates",
    "stale_measurements",
    "reference_timeouts",
    "late_references",
    "future_steps",
)


def _timeout(value: Any) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and value >= 0):
        raise ValueError(f"timeout_s must be a finite number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ReadyStep:
    """The inputs of one step, joined: what the controller computes step k from."""

    measurement: Measurement
    estimate: Any | None  # the GP estimate for step k (None: k = 0, not awaited or missing)
    reference: DroopReference | None  # the droop reference of step k (None: none came)
    timed_out: bool  # released without every awaited input
    arrived: float  # when its measurement arrived (the time given with it) [s]


class StepJoin:
    """Joins measurement, estimate and droop reference per step; see the module doc.

    ``timeout_s``, ``wait_for_estimate`` and ``wait_for_reference`` may be changed
    between events (the node's parameters); ``next_k`` is the first step not yet released;
    ``window``: how far ahead of the expected step an input may be.
    """

    def __init__(
        self,
        timeout_s: float,
        wait_for_estimate: bool = True,
        wait_for_reference: bool = False,
        window: int = 100,
    ) -> None:
        self.timeout_s = _timeout(timeout_s)
        self.wait_for_estimate = bool(wait_for_estimate)
        self.wait_for_reference = bool(wait_for_reference)
        self._window = StepWindow(window)
        self.next_k = 0
        self.counts = dict.fromkeys(COUNTERS, 0)
        self._pending: Measurement | None = None
        self._arrived = 0.0
        self._estimates: dict[int, Any] = {}
        self._references: dict[int, DroopReference] = {}

    # ---- events ----------------------------------------------------------------------
    def on_measurement(self, m: Measurement, now: float) -> list[ReadyStep]:
        """The measurement of step ``m.k`` arrived at ``now``."""
        p = self._pending
        verdict = self._window.classify(m.k, self.next_k if p is None else p.k + 1)
        if verdict == STALE:
            self.counts["stale_measurements"] += 1
            return []
        if verdict == FUTURE:
            self.counts["future_steps"] += 1
            return []
        ready = [self._release(timed_out=True)] if p is not None else []
        self._pending, self._arrived = m, now
        if self._complete(m.k):
            ready.append(self._release(timed_out=False))
        return ready

    def on_estimate(self, step: int, estimate: Any) -> list[ReadyStep]:
        """The GP estimate for ``step`` arrived."""
        if step < self.next_k:
            self.counts["late_estimates"] += 1
            return []
        if self._beyond(step):
            return []
        self._estimates[step] = estimate
        return self._release_if_complete(step)

    def on_reference(self, reference: DroopReference) -> list[ReadyStep]:
        """The droop reference of step ``reference.k`` arrived."""
        if reference.k < self.next_k:
            self.counts["late_references"] += 1
            return []
        if self._beyond(reference.k):
            return []
        self._references[reference.k] = reference
        return self._release_if_complete(reference.k)

    def on_tick(self, now: float) -> list[ReadyStep]:
        """Time passes: a step waiting ``timeout_s`` or longer is released incomplete."""
        if self._pending is not None and now - self._arrived >= self.timeout_s:
            return [self._release(timed_out=True)]
        return []

    # ---- the join ----------------------------------------------------------------------
    def _beyond(self, step: int) -> bool:
        """An input for a step more than the window ahead of the next one: counted."""
        p = self._pending
        latest = self.next_k if p is None else p.k + 1  # the estimate for k+1 comes during k
        if step - latest > self._window.window:
            self.counts["future_steps"] += 1
            return True
        return False

    def _complete(self, k: int) -> bool:
        """Every input of step k besides its measurement that is awaited is in."""
        estimate_in = k == 0 or not self.wait_for_estimate or k in self._estimates
        return estimate_in and (not self.wait_for_reference or k in self._references)

    def _release_if_complete(self, step: int) -> list[ReadyStep]:
        p = self._pending
        if p is not None and p.k == step and self._complete(step):
            return [self._release(timed_out=False)]
        return []

    def _release(self, timed_out: bool) -> ReadyStep:
        m, self._pending = self._pending, None
        k = m.k
        estimate = self._estimates.pop(k, None)
        reference = self._references.pop(k, None)
        for kept in (self._estimates, self._references):
            for s in [s for s in kept if s < k]:
                del kept[s]
        self.next_k = k + 1
        self.counts["estimate_timeouts"] += timed_out
        if self.wait_for_reference and reference is None:
            self.counts["reference_timeouts"] += 1
        return ReadyStep(m, estimate, reference, timed_out, self._arrived)
