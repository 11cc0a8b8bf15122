"""The controller's per-step join (lrmpc_ros.nodes.step_join) without ROS: which step is
released when, with which inputs, and what is counted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lrmpc_ros.common.signals import DroopReference, Measurement
from lrmpc_ros.nodes.step_join import COUNTERS, StepJoin


def meas(k: int) -> Measurement:
    z = np.zeros(2)
    return Measurement(k, k * 250e-6, z, z, z, 0.0)


def ref(k: int) -> DroopReference:
    return DroopReference(k, np.array([480.0 + k, 0.0]), 376.9, 59.99, {})


def released(ready) -> list[tuple]:
    """(k, estimate, reference step or None, timed_out) of each released step, in order."""
    return [
        (
            s.measurement.k,
            s.estimate,
            None if s.reference is None else s.reference.k,
            s.timed_out,
        )
        for s in ready
    ]


def counts(**nonzero) -> dict:
    return {**dict.fromkeys(COUNTERS, 0), **nonzero}


def test_in_order_step_zero_needs_no_estimate_later_steps_wait_for_theirs():
    j = StepJoin(1.0)
    assert released(j.on_measurement(meas(0), 0.0)) == [(0, None, None, False)]
    assert j.on_estimate(1, "est1") == []  # published during step 0, FOR step 1
    assert released(j.on_measurement(meas(1), 1e-3)) == [(1, "est1", None, False)]
    assert j.on_measurement(meas(2), 2e-3) == []  # its estimate is not in yet
    assert released(j.on_estimate(2, "est2")) == [(2, "est2", None, False)]
    assert j.next_k == 3 and j.counts == counts()


def test_estimates_out_of_order_are_kept_for_their_steps():
    j = StepJoin(1.0)
    j.on_measurement(meas(0), 0.0)
    assert j.on_estimate(3, "est3") == [] and j.on_estimate(2, "est2") == []
    assert j.on_estimate(1, "est1") == []
    assert released(j.on_measurement(meas(1), 0.0)) == [(1, "est1", None, False)]
    assert released(j.on_measurement(meas(2), 0.0)) == [(2, "est2", None, False)]
    assert released(j.on_measurement(meas(3), 0.0)) == [(3, "est3", None, False)]


def test_late_estimate_is_counted_and_dropped():
    j = StepJoin(1.0)
    j.on_measurement(meas(0), 0.0)
    assert j.on_estimate(0, "for a step already computed") == []
    assert j.counts == counts(late_estimates=1)
    assert j.on_measurement(meas(1), 0.0) == []  # still waits for the estimate of 1


def test_stale_and_duplicate_measurements_are_counted_and_dropped():
    j = StepJoin(1.0)
    j.on_measurement(meas(0), 0.0)
    assert j.on_measurement(meas(0), 0.1) == []  # step 0 was computed
    assert j.on_measurement(meas(1), 0.2) == []  # waits for its estimate
    assert j.on_measurement(meas(1), 0.3) == []  # the same step again: not a release
    assert j.counts == counts(stale_measurements=2)
    step = j.on_tick(1.2)  # the timeout runs from the first arrival (0.2), not the second
    assert released(step) == [(1, None, None, True)] and step[0].arrived == 0.2


def test_timeout_releases_the_waiting_step_without_its_estimate():
    j = StepJoin(0.5)
    j.on_measurement(meas(0), 10.0)
    assert j.on_measurement(meas(1), 10.0) == []
    assert j.on_tick(10.499) == []
    assert released(j.on_tick(10.5)) == [(1, None, None, True)]
    assert j.on_tick(11.0) == []  # nothing waits
    assert j.on_estimate(1, "too late") == []
    assert j.counts == counts(estimate_timeouts=1, late_estimates=1)


def test_measurement_of_the_next_step_releases_the_waiting_one_first():
    j = StepJoin(100.0)
    j.on_measurement(meas(0), 0.0)
    assert j.on_measurement(meas(1), 0.0) == []
    j.on_estimate(2, "est2")
    # the plant moved on: 1 goes without its estimate, then 2 (complete) at once
    assert released(j.on_measurement(meas(2), 0.1)) == [
        (1, None, None, True),
        (2, "est2", None, False),
    ]
    assert j.on_measurement(meas(3), 0.2) == []
    assert released(j.on_measurement(meas(4), 0.3)) == [(3, None, None, True)]
    assert j.counts == counts(estimate_timeouts=2)


def test_inputs_of_skipped_steps_are_dropped_at_a_later_release():
    j = StepJoin(1.0)
    j.on_measurement(meas(0), 0.0)
    for k in (1, 2, 3):
        j.on_estimate(k, f"est{k}")
    assert released(j.on_measurement(meas(3), 0.0)) == [(3, "est3", None, False)]
    assert j._estimates == {}  # 1 and 2 never had a measurement: dropped, not kept forever


def test_not_waiting_for_the_estimate_uses_it_only_if_already_in():
    j = StepJoin(1.0, wait_for_estimate=False)
    j.on_measurement(meas(0), 0.0)
    assert released(j.on_measurement(meas(1), 0.0)) == [(1, None, None, False)]
    j.on_estimate(2, "est2")
    assert released(j.on_measurement(meas(2), 0.0)) == [(2, "est2", None, False)]
    j.wait_for_estimate = True  # a parameter change applies from the next event on
    assert j.on_measurement(meas(3), 0.0) == []


def test_droop_reference_of_the_step_is_awaited_too():
    j = StepJoin(0.5, wait_for_reference=True)
    assert j.on_measurement(meas(0), 0.0) == []  # k = 0 needs no estimate, but its reference
    assert released(j.on_reference(ref(0))) == [(0, None, 0, False)]
    j.on_reference(ref(1))
    assert j.on_measurement(meas(1), 0.0) == []  # the estimate of 1 is missing
    step = j.on_estimate(1, "est1")
    assert released(step) == [(1, "est1", 1, False)]
    assert step[0].reference.r.tolist() == [481.0, 0.0]
    j.on_estimate(2, "est2")
    assert j.on_measurement(meas(2), 1.0) == []  # now the reference is missing
    assert released(j.on_tick(1.5)) == [(2, "est2", None, True)]
    assert j.on_reference(ref(2)) == []
    assert j.counts == counts(estimate_timeouts=1, reference_timeouts=1, late_references=1)


def test_droop_reference_without_gp():
    j = StepJoin(0.5, wait_for_estimate=False, wait_for_reference=True)
    j.on_reference(ref(0))
    assert released(j.on_measurement(meas(0), 0.0)) == [(0, None, 0, False)]
    assert j.on_measurement(meas(1), 0.0) == []
    assert released(j.on_reference(ref(1))) == [(1, None, 1, False)]


def test_zero_timeout_releases_at_the_first_tick():
    j = StepJoin(0.0)
    j.on_measurement(meas(0), 5.0)
    j.on_measurement(meas(1), 5.0)
    assert released(j.on_tick(5.0)) == [(1, None, None, True)]


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "1", True])
def test_bad_timeout_is_refused(bad):
    with pytest.raises(ValueError, match="timeout_s"):
        StepJoin(bad)


def test_an_input_far_ahead_neither_moves_the_join_nor_fills_it():
    """One measurement (or estimate, or droop reference) for step k + 1000 is refused and
    counted; the genuine step k+1 after it is computed as if it had never come."""
    j = StepJoin(1.0, window=100)
    assert released(j.on_measurement(meas(0), 0.0)) == [(0, None, None, False)]
    assert j.on_measurement(meas(1000), 1e-3) == []
    assert j.on_estimate(5000, "bogus") == [] and j.on_estimate(1, "est1") == []
    assert released(j.on_measurement(meas(1), 2e-3)) == [(1, "est1", None, False)]
    assert j._estimates == {} and j.next_k == 2
    assert j.counts == counts(future_steps=2)
    jr = StepJoin(1.0, wait_for_reference=True, window=100)
    assert jr.on_reference(ref(10_000)) == [] and jr._references == {}
    assert jr.counts == counts(future_steps=1)
    # within the window an input for a later step is kept until its step
    assert j.on_estimate(50, "est50") == [] and 50 in j._estimates


def test_a_measurement_stream_that_is_really_ahead_is_followed():
    """Free-running, a controller that fell more than the window behind: the first
    measurement far ahead is refused, the next one that continues it is taken."""
    j = StepJoin(1.0, wait_for_estimate=False, window=100)
    j.on_measurement(meas(0), 0.0)
    assert j.on_measurement(meas(400), 1.0) == []
    assert released(j.on_measurement(meas(402), 1.1)) == [(402, None, None, False)]
    assert j.next_k == 403 and j.counts == counts(future_steps=1)
