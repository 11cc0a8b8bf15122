"""Units and readable aliases of the channel names of lrmpc_ros's JointState topics.

A channel name is ``key``, ``key[i]``, ``key[i,j]`` or ``key:tag`` (see
lrmpc_ros.ros_common.wire); the unit is looked up by ``key`` (and for the state vectors
by the element index: ``x_meas[2]`` is i_fd in A). Unknown channels have no unit.
"""

from __future__ import annotations

import re

STATE = ("v_d", "v_q", "i_fd", "i_fq")
STATE_UNITS = ("V", "V", "A", "A")

UNITS: dict[str, str] = {
    # measurement, command, reference
    "t": "s",
    "v_d": "V",
    "v_q": "V",
    "i_fd": "A",
    "i_fq": "A",
    "i_od": "A",
    "i_oq": "A",
    "theta": "rad",
    "u_d": "V",
    "u_q": "V",
    "omega": "rad/s",
    # controller_status rows
    "i_o_meas": "A",
    "r": "V",
    "u": "V",
    "step_time_us": "us",
    "qp_time_us": "us",
    "post_step_us": "us",
    "gp_mean": "A",
    "gp_radius": "A",
    "margin.v_d": "V",
    "margin.v_q": "V",
    "margin.i_fd": "A",
    "margin.i_fq": "A",
    "margin.u": "V",
    # plant_truth rows
    "i_o": "A",
    "u_cmd": "V",
    "u_applied": "V",
    "t_fine": "s",
    "v_abc": "V",
    "i_o_abc": "A",
    # gp_estimate
    "mean": "A",
    "var": "A^2",
    "radius": "A",
    "dmu": "A",
    "sigma_n": "A",
    # droop
    "P": "W",
    "Q": "var",
    "p_filtered": "W",
    "q_filtered": "var",
    "f": "Hz",
    "f_hz": "Hz",
    "v_ref": "V",
}

# vectors whose elements are the DG state [v_d, v_q, i_fd, i_fq]
STATE_VECTORS = frozenset({"x", "x_meas", "x_true"})
# two-element dq vectors: element 0 is d, 1 is q
DQ_VECTORS = {
    "i_o_meas": ("i_od", "i_oq"),
    "i_o": ("i_od", "i_oq"),
    "r": ("v_d*", "v_q*"),
    "u": ("u_d", "u_q"),
    "u_cmd": ("u_d", "u_q"),
    "u_applied": ("u_d", "u_q"),
    "gp_mean": ("i_od", "i_oq"),
    "gp_radius": ("i_od", "i_oq"),
}

INTEGER_CHANNELS = frozenset({"step", "k", "status", "qp_iterations", "missed", "saturated"})


_INDEX = re.compile(r"^(?P<key>[^\[\]:=]+)(?:\[(?P<idx>[0-9,]*)\])?(?::(?P<tag>\w+))?$")


def split_channel(name: str) -> tuple[str, tuple[int, ...] | None, str]:
    """``'x_meas[2]'`` -> ('x_meas', (2,), ''); ``'n:int'`` -> ('n', None, 'int')."""
    m = _INDEX.match(name)
    if not m:
        return name, None, ""
    idx = m.group("idx")
    index = tuple(int(s) for s in idx.split(",") if s) if idx is not None else None
    return m.group("key"), index, m.group("tag") or ""


def unit_of(name: str) -> str:
    key, index, tag = split_channel(name)
    if tag in ("int", "bool", "str", "none", "empty"):
        return ""
    if key in STATE_VECTORS and index and len(index) <= 2 and index[-1] < 4:
        return STATE_UNITS[index[-1]]  # x_meas[i] or, in a block of steps, x_meas[j,i]
    if key in UNITS:
        return UNITS[key]
    # "hyperparameters.0.sigma_n", "estimate.mean": the last dotted segment
    last = key.rsplit(".", 1)[-1]
    return UNITS.get(last, "")


def alias_of(name: str) -> str:
    """A readable name for vector elements (``x_meas[2]`` -> ``i_fd``), else ''."""
    key, index, _ = split_channel(name)
    if not index or len(index) > 2:
        return ""
    i = index[-1]  # the element (a block of steps indexes [step, element])
    if key in STATE_VECTORS and i < 4:
        return STATE[i]
    pair = DQ_VECTORS.get(key)
    if pair and i < 2:
        return pair[i]
    return ""


def is_integer_channel(name: str) -> bool:
    key, _, tag = split_channel(name)
    return key in INTEGER_CHANNELS or tag in ("int", "bool") or key.startswith("ros.")
