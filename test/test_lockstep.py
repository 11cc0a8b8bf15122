"""The plant's lockstep barrier (plant_sim_node.lockstep) without ROS: when a step is
complete, what is applied when a command is late, missing or sent twice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plant_sim_node.lockstep import LockstepBarrier

HELD = {"dg1": np.array([-1.0, -1.0]), "dg2": np.array([-2.0, -2.0])}


def u(x: float) -> np.ndarray:
    return np.array([x, 0.0])


def applied(cmds) -> dict[str, float]:
    return {dg: float(v[0]) for dg, v in cmds.u.items()}


def test_step_completes_when_every_dg_commanded_in_any_order():
    b = LockstepBarrier(["dg1", "dg2"], 1.0)
    b.open(0.0)
    assert not b.command("dg2", 0, u(2.0))
    assert b.command("dg1", 0, u(1.0))  # the last one in: advance now
    cmds = b.take(HELD)
    assert (cmds.k, applied(cmds), cmds.missed) == (0, {"dg1": 1.0, "dg2": 2.0}, (False, False))
    assert list(cmds.u) == ["dg1", "dg2"]  # barrier order, not arrival order
    assert b.k == 1 and not b.waiting
    b.open(1e-3)
    assert not b.command("dg1", 1, u(3.0)) and b.command("dg2", 1, u(4.0))
    assert applied(b.take(HELD)) == {"dg1": 3.0, "dg2": 4.0}
    assert b.missed == b.late == b.duplicate == {"dg1": 0, "dg2": 0}


def test_timeout_holds_the_previous_command_of_the_missing_dg():
    b = LockstepBarrier(["dg1", "dg2"], 0.5)
    b.open(10.0)
    b.command("dg1", 0, u(1.0))
    assert b.overdue(10.499) == ()
    assert b.overdue(10.5) == ("dg2",)
    cmds = b.take(HELD)
    assert applied(cmds) == {"dg1": 1.0, "dg2": -2.0} and cmds.missed == (False, True)
    assert b.missed == {"dg1": 0, "dg2": 1}
    b.open(11.0)  # the timeout runs from the new step's opening
    assert b.overdue(11.4) == ()


def test_late_command_is_counted_and_not_applied():
    b = LockstepBarrier(["dg1"], 0.5)
    b.open(0.0)
    b.take(HELD)  # step 0 went without dg1 (timed out)
    b.open(1.0)
    assert not b.command("dg1", 0, u(9.0))
    assert b.late == {"dg1": 1}
    assert b.command("dg1", 1, u(1.0))
    assert applied(b.take(HELD)) == {"dg1": 1.0}


def test_duplicate_command_keeps_the_first():
    b = LockstepBarrier(["dg1", "dg2"], 1.0)
    b.open(0.0)
    assert not b.command("dg1", 0, u(1.0))
    assert not b.command("dg1", 0, u(5.0))  # not complete, and not replacing
    assert b.duplicate == {"dg1": 1, "dg2": 0}
    assert b.command("dg2", 0, u(2.0))
    assert applied(b.take(HELD)) == {"dg1": 1.0, "dg2": 2.0}


def test_commands_before_the_start_or_for_a_later_step_are_ignored():
    b = LockstepBarrier(["dg1"], 1.0)
    assert not b.command("dg1", 0, u(1.0))  # not open yet (the run has not started)
    assert b.overdue(100.0) == ()
    b.open(0.0)
    assert not b.command("dg1", 1, u(1.0))  # a step that is not open
    assert b.late == {"dg1": 0} and b.take(HELD).missed == (True,)
    with pytest.raises(ValueError, match="dg must be one of"):
        b.command("dg9", 1, u(0.0))


def test_free_running_never_completes_nor_times_out():
    b = LockstepBarrier(["dg1", "dg2"], 0.1, free_running=True)
    b.open(0.0)
    assert not b.command("dg1", 0, u(1.0)) and not b.command("dg2", 0, u(2.0))
    assert b.overdue(1e6) == ()
    assert applied(b.take(HELD)) == {"dg1": 1.0, "dg2": 2.0}  # the wall timer's tick
    b.open(1.0)
    b.command("dg2", 1, u(3.0))
    cmds = b.take(HELD)
    assert applied(cmds) == {"dg1": -1.0, "dg2": 3.0} and cmds.missed == (True, False)


def test_frequencies_of_the_step_only_finite_and_in_barrier_order():
    b = LockstepBarrier(["dg1", "dg2", "dg3"], 1.0)
    b.open(0.0)
    b.command("dg3", 0, u(3.0), 60.02)
    b.command("dg2", 0, u(2.0), math.nan)  # no frequency this step: the plant keeps its last
    b.command("dg1", 0, u(1.0), 59.97)
    cmds = b.take(HELD | {"dg3": u(0.0)})
    assert list(cmds.frequencies.items()) == [("dg1", 59.97), ("dg3", 60.02)]
    b.open(1.0)
    b.command("dg1", 1, u(1.0))
    assert b.take(HELD | {"dg3": u(0.0)}).frequencies == {}


@pytest.mark.parametrize(
    "dgs, timeout, error",
    [
        ([], 1.0, "dgs"),
        (["a", "a"], 1.0, "dgs"),
        (["a"], 0.0, "timeout_s"),
        (["a"], math.inf, "timeout_s"),
    ],
)
def test_bad_settings_are_refused(dgs, timeout, error):
    with pytest.raises(ValueError, match=error):
        LockstepBarrier(dgs, timeout)


def test_a_command_for_a_step_not_yet_measured_is_counted_and_ignored():
    """No controller can have computed step k+1 before its measurement: an outsider's
    (or a confused) command for it changes nothing and is counted per DG."""
    b = LockstepBarrier(["dg1", "dg2"], 1.0)
    b.open(0.0)
    assert not b.command("dg1", 1, u(9.0)) and not b.command("dg2", 10**6, u(9.0))
    assert b.future == {"dg1": 1, "dg2": 1}
    assert not b.command("dg1", 0, u(1.0)) and b.command("dg2", 0, u(2.0))
    assert applied(b.take(HELD)) == {"dg1": 1.0, "dg2": 2.0}
