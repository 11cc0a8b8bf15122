"""The controller step in two halves: ``command`` (u(k), the deadline's path) and
``finish_step`` (what only the record and later steps use), against ``make_step``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.inprocess import run_inprocess
from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.apps.results.summary import summarize
from lrmpc_ros.control.base import ControllerInput
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator

#: wall-clock entries of ``extra`` (never equal between two controllers)
TIMED = {"post_step_us"}


def _stacks(kind, scenario, n=3):
    dg = scenario.dg_names[0]
    settings = default_settings([dg], kind)[dg]
    return [build_dg_stack(kind, scenario, dg, settings, with_estimator=False) for _ in range(n)]


def _untimed(d):
    return {k: v for k, v in d.items() if k not in TIMED}


def _same(a, b):
    """Bit for bit, NaN equal to NaN, arrays element by element."""
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = np.asarray(a[key], dtype=float), np.asarray(b[key], dtype=float)
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=True):
            return False
    return True


@pytest.mark.parametrize("kind", ["lrmpc", "rmpc", "mpc", "pi"])
def test_command_then_finish_step_is_make_step_bit_for_bit(kind):
    """Three controllers see the same closed loop (driven by the first): make_step;
    command then finish_step; command alone (the next command finishes the step before).
    u, the margins and every untimed extra agree bit for bit at every step."""
    scenario = load_scenario("single-dg-harmonic")
    stacks = _stacks(kind, scenario)
    whole, halves, commands_only = (st.controller for st in stacks)
    sim = make_simulator(scenario, seed=0)
    for k in range(300):  # past the load switching on at 50 ms (step 200)
        m = sim.measure()[scenario.dg_names[0]]
        inp = ControllerInput(k, m.t, m.x, m.i_o_dq, stacks[0].reference(m.t))
        a = whole.make_step(inp)
        b = halves.command(inp)
        if kind != "pi":
            assert "w_inside" not in b.extra  # filled in by finish_step
        halves.finish_step()
        c = commands_only.command(inp)
        assert np.array_equal(a.u, b.u) and np.array_equal(a.u, c.u), k
        assert _same(a.margins, b.margins) and _same(_untimed(a.extra), _untimed(b.extra)), k
        assert a.status == b.status == c.status
        if kind != "pi":
            assert b.extra["post_step_us"] >= 0.0
        sim.make_step({scenario.dg_names[0]: a.u})


def test_finish_step_without_a_command_does_nothing():
    (stack,) = _stacks("lrmpc", load_scenario("single-dg-harmonic"), n=1)
    ctrl = stack.controller
    ctrl.finish_step()
    ctrl.finish_step()
    r = stack.reference(0.0)
    out = ctrl.make_step(ControllerInput(0, 0.0, np.array([r[0], r[1], 0.0, 0.0]), np.zeros(2), r))
    ctrl.finish_step()  # already finished by make_step: nothing is scored twice
    assert math.isnan(out.extra["w_inside"]) and math.isnan(out.extra["w1_inside"])


def test_summary_counts_late_commands_and_overrun_periods():
    """deadline_misses: steps whose command took longer than T_s; period_overruns: steps
    whose command and bookkeeping together did (synthetic times, T_s = 250 us)."""
    scenario = load_scenario("single-dg-harmonic")
    rec, _ = run_inprocess(scenario, "lrmpc", seed=0, progress=False, run_estimator=False)
    d = rec.dgs["dg1"]
    n = d["step_time_us"].size
    T_s_us = 1e6 * float(rec.meta["T_s"])
    step = np.full(n, 0.5 * T_s_us)
    post = np.full(n, 0.1 * T_s_us)
    step[:3] = 1.2 * T_s_us  # late commands (and overruns)
    post[10:17] = 0.6 * T_s_us  # in time, but the period overruns
    d["step_time_us"], d["post_step_us"] = step, post
    s = summarize(rec)["dgs"]["dg1"]
    assert s["deadline_misses"] == 3
    assert s["period_overruns"] == 10
    assert s["post_step_us"]["median"] == pytest.approx(0.1 * T_s_us)
