"""What a node takes from the wire (lrmpc_ros.common.inbound, .bounds), without ROS: the
bounds follow from the DG's ratings, genuine signals come back bit for bit, every fault of
the matrix in docs/faults.md is refused with its counter, and no input whatever raises
anything but Rejected (property-based)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrmpc_ros.common import inbound
from lrmpc_ros.common.bounds import AHEAD, EXPECTED, FUTURE, STALE, SignalBounds, StepWindow
from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.inbound import Rejected
from lrmpc_ros.common.signals import (
    COMMAND_CHANNELS,
    COMMAND_CHANNELS_F,
    DROOP_REFERENCE_CHANNELS,
    MEASUREMENT_CHANNELS,
    Measurement,
)

P = DGParameters()
B = SignalBounds.of(P)
T_S = 250e-6


def test_bounds_follow_from_table_one():
    """600 V, 3 MVA, V_dc 2000 V, 60 Hz, T_s 250 us, computed here by hand."""
    v_peak = 600.0 * math.sqrt(2.0 / 3.0)  # 489.90 V
    i_peak = 3e6 / (1.5 * v_peak)  # 4082.5 A
    assert B.v_abs == pytest.approx(10 * v_peak) and 4898 < B.v_abs < 4900
    assert B.i_abs == pytest.approx(10 * i_peak) and 40_824 < B.i_abs < 40_826
    assert B.u_abs == pytest.approx(10 * 2000.0 / math.sqrt(3.0))
    assert B.f_range == (30.0, 90.0)
    assert B.v_ref_abs == pytest.approx(1.5 * v_peak)
    assert B.step_window == 100 and B.T_s == T_S
    assert B.omega_range == pytest.approx((2 * math.pi * 30, 2 * math.pi * 90))
    # a DG of other ratings gets other bounds, from the same place
    small = SignalBounds.of(DGParameters(S_base=1e6, V_base=400.0, T_s=1e-3, delay=5e-4), 1.2)
    assert small.v_ref_abs == pytest.approx(1.2 * 400.0 * math.sqrt(2 / 3))
    assert small.step_window == 25
    with pytest.raises(ValueError, match="v_max_pu"):
        SignalBounds.of(P, math.nan)


def test_step_window_follows_a_stream_but_one_message_cannot_move_it():
    w = StepWindow(100)
    assert [w.classify(k, 10) for k in (9, 10, 11, 110)] == [STALE, EXPECTED, AHEAD, AHEAD]
    assert w.classify(1010, 10) == FUTURE  # one message for k + 1000: refused
    assert w.classify(11, 11) == EXPECTED  # the genuine stream goes on
    assert w.classify(1010, 12) == FUTURE  # the same far step again: still refused
    assert w.classify(1010, 12) == FUTURE
    # a reader that really fell behind (free-running): the next message continues the
    # refused one, and is followed
    w = StepWindow(100)
    assert w.classify(500, 10) == FUTURE
    assert w.classify(503, 10) == AHEAD
    with pytest.raises(ValueError):
        StepWindow(0)


def _meas_values(k=7, **change) -> np.ndarray:
    m = Measurement(
        k, k * T_S, np.array([489.1, -3.2]), np.array([120.5, 7.25]), np.array([118.0, -40.0]), 1.0
    )
    v = m.values()
    for name, value in change.items():
        v[MEASUREMENT_CHANNELS.index(name)] = value
    return v


def test_a_genuine_measurement_comes_back_bit_for_bit():
    v = _meas_values(k=3999)
    m = inbound.measurement(MEASUREMENT_CHANNELS, v, B)
    assert m.k == 3999 and m.t == 3999 * T_S and m.theta == 1.0
    assert np.concatenate([m.x, m.i_o_dq]).tobytes() == v[2:8].tobytes()


@pytest.mark.parametrize(
    "change, error",
    [
        ({"v_d": math.nan}, "'v_d' must be finite"),
        ({"i_oq": math.inf}, "'i_oq' must be finite"),
        ({"i_fd": -1e6}, "'i_fd' must be finite, |x| <= 40824"),
        ({"v_q": 5000.0}, "'v_q' must be finite, |x| <= 4898"),
        ({"theta": 7.0}, "'theta'"),
        ({"step": math.inf}, "step must be an integer"),
        ({"step": 7.5}, "step must be an integer"),
        ({"step": -1.0}, "step must be an integer"),
        ({"step": 2.0**60}, "step must be an integer"),
        ({"t": 1e20}, "is not the time of step 7"),
        ({"t": math.nan}, "is not the time of step 7"),
        ({"t": 8 * T_S}, "is not the time of step 7"),
    ],
)
def test_a_bad_measurement_is_refused_naming_the_channel(change, error):
    with pytest.raises(Rejected, match=error.replace("|", r"\|").replace("(", r"\(")) as exc:
        inbound.measurement(MEASUREMENT_CHANNELS, _meas_values(**change), B)
    assert exc.value.counter == "bad_messages"


@pytest.mark.parametrize("i", range(len(MEASUREMENT_CHANNELS)))
def test_every_channel_name_of_a_measurement_is_checked(i):
    names = list(MEASUREMENT_CHANNELS)
    names[i] = names[i] + "x"
    with pytest.raises(Rejected, match="measurement: layout"):
        inbound.measurement(names, _meas_values(), B)
    with pytest.raises(Rejected, match="measurement: layout"):
        inbound.measurement(MEASUREMENT_CHANNELS[:-1], _meas_values()[:-1], B)


def test_commands_layout_bounds_and_frequency():
    k, u, f = inbound.command(COMMAND_CHANNELS, [5.0, 1154.7, -3.0], B)
    assert (k, u.tolist(), f) == (5, [1154.7, -3.0], None)
    k, u, f = inbound.command(COMMAND_CHANNELS_F, [5.0, 1.0, 2.0, math.nan], B)
    assert math.isnan(f)  # under droop before the first reference: the plant keeps its own
    for values, error in [
        ([5.0, 1e6, 0.0], "'u_d' must be finite"),  # the outsider's 1e6 V command
        ([5.0, 0.0, math.nan], "'u_q' must be finite"),
        ([math.inf, 0.0, 0.0], "step must be an integer"),
    ]:
        with pytest.raises(Rejected, match=error):
            inbound.command(COMMAND_CHANNELS, values, B)
    for f_bad in (math.inf, 0.0, 1e3, -60.0):
        with pytest.raises(Rejected, match="f must be in"):
            inbound.command(COMMAND_CHANNELS_F, [5.0, 1.0, 2.0, f_bad], B)
    with pytest.raises(Rejected, match="layout"):
        inbound.command(["step", "u_q", "u_d"], [5.0, 1.0, 2.0], B)


def test_a_reference_from_outside_stays_inside_the_constraint_set():
    r, omega = inbound.reference(["v_d", "v_q", "omega"], [480.0, 0.0, 376.99], B)
    assert r.tolist() == [480.0, 0.0] and omega == 376.99
    lim = 1.5 * P.v_peak
    assert inbound.reference(["v_d", "v_q"], [0.999 * lim, -0.999 * lim], B)[1] is None
    for values, error in [
        ([1e6, 0.0], "'v_d' must be finite, |x| <= 734.8"),  # the matrix' v_d = 1e6 V
        ([1.001 * lim, 0.0], "'v_d'"),
        ([0.0, math.nan], "'v_q'"),
    ]:
        with pytest.raises(Rejected, match=error.replace("|", r"\|")):
            inbound.reference(["v_d", "v_q"], values, B)
    with pytest.raises(Rejected, match="omega must be in"):
        inbound.reference(["v_d", "v_q", "omega"], [480.0, 0.0, math.inf], B)


def test_droop_reference_round_trip_and_bounds():
    values = [12.0, 489.5, 1.25, 376.5, 59.92, 3.4e5, -1.2e5, 3.3e5, -1.1e5]
    ref = inbound.droop_reference(DROOP_REFERENCE_CHANNELS, values, B)
    assert ref.k == 12 and ref.r.tolist() == [489.5, 1.25]
    assert (ref.omega, ref.f_hz) == (376.5, 59.92)
    assert ref.extras == {"p": 3.4e5, "q": -1.2e5, "p_filt": 3.3e5, "q_filt": -1.1e5}
    for i, bad in [(1, 1e5), (3, 10.0), (4, 0.0), (4, math.inf), (5, math.nan), (0, -3.0)]:
        v = list(values)
        v[i] = bad
        with pytest.raises(Rejected):
            inbound.droop_reference(DROOP_REFERENCE_CHANNELS, v, B)


def test_frames_and_run_ids():
    assert inbound.run_frame("ab12", "dg1/dq") == "ab12/dg1/dq"
    assert inbound.run_frame("", "dg1/dq") == "dg1/dq"
    assert inbound.expected_frame("", "dg1/dq") is None
    inbound.check_frame("ab12/dg1/dq", "ab12/dg1/dq")
    inbound.check_frame("anything", None)
    for frame in ("dg1/dq", "ab13/dg1/dq", "ab12/dg2/dq", ""):
        with pytest.raises(Rejected) as exc:
            inbound.check_frame(frame, "ab12/dg1/dq")
        assert exc.value.counter == "foreign_messages"
    assert inbound.check_run_id("0123abcd_X") == "0123abcd_X"
    for bad in ("a/b", "a b", "x" * 65, 5, None):
        with pytest.raises(ValueError):
            inbound.check_run_id(bad)


# ---- property-based: whatever arrives, a decoder answers with a signal or Rejected ----
_names = st.lists(
    st.sampled_from([*MEASUREMENT_CHANNELS, *DROOP_REFERENCE_CHANNELS, "omega", "x", ""]),
    max_size=12,
)
_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def _layout_or_garbage(layout):
    """Half the time the right names with arbitrary values, else arbitrary names."""
    right = st.lists(_floats, min_size=len(layout), max_size=len(layout)).map(
        lambda v: (list(layout), v)
    )
    wrong = st.tuples(_names, st.lists(_floats, max_size=12))
    return st.one_of(right, wrong)


def _taken_or_refused(decode, names, values):
    try:
        out = decode(names, values, B)
    except Rejected:
        return None
    return out


@settings(max_examples=300, deadline=None)
@given(_layout_or_garbage(MEASUREMENT_CHANNELS))
def test_fuzz_measurement(message):
    m = _taken_or_refused(inbound.measurement, *message)
    if m is not None:  # what passes is a sample the cores accept
        x = np.concatenate([m.v_dq, m.i_f_dq, m.i_o_dq])
        assert np.all(np.isfinite(x)) and abs(m.t - m.k * T_S) <= T_S / 2
        assert np.all(np.abs(m.v_dq) <= B.v_abs) and np.all(np.abs(m.i_o_dq) <= B.i_abs)


@settings(max_examples=300, deadline=None)
@given(st.one_of(_layout_or_garbage(COMMAND_CHANNELS), _layout_or_garbage(COMMAND_CHANNELS_F)))
def test_fuzz_command(message):
    out = _taken_or_refused(inbound.command, *message)
    if out is not None:
        k, u, f = out
        assert isinstance(k, int) and k >= 0 and np.all(np.abs(u) <= B.u_abs)
        assert f is None or math.isnan(f) or B.f_range[0] <= f <= B.f_range[1]


@settings(max_examples=300, deadline=None)
@given(st.one_of(_layout_or_garbage(["v_d", "v_q"]), _layout_or_garbage(DROOP_REFERENCE_CHANNELS)))
def test_fuzz_references(message):
    r = _taken_or_refused(inbound.reference, *message)
    if r is not None:
        assert np.all(np.abs(r[0]) <= B.v_ref_abs)
    d = _taken_or_refused(inbound.droop_reference, *message)
    if d is not None:
        assert np.all(np.isfinite(d.r)) and B.f_range[0] <= d.f_hz <= B.f_range[1]
