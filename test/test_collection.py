"""The orchestrator's RunCollection without ROS: it takes only its run's messages, only
blocks of its topics' rows, counts a step the plant marks missed as covered, and nothing
a message holds can raise."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from lrmpc_ros.apps.orchestrator.collection import RunCollection
from lrmpc_ros.common import codec

T_S = 250e-6
RUN = "ab12"


def block(frame: str, rows: list[dict]) -> SimpleNamespace:
    names, values = codec.RowCodec().encode(codec.stack_rows(rows))
    return SimpleNamespace(header=SimpleNamespace(frame_id=frame), name=names, position=values)


def status_rows(steps) -> list[dict]:
    return [{"k": k, "t": k * T_S, "u": np.zeros(2), "status": 0.0} for k in steps]


def truth_rows(steps, missed=()) -> list[dict]:
    return [
        {
            "step": k,
            "t": k * T_S,
            "x": np.zeros(4),
            "u_applied": np.zeros(2),
            "missed": float(k in missed),
            "t_fine": np.zeros(10),
            "v_abc": np.zeros((3, 10)),
        }
        for k in steps
    ]


def done(run_id: str | None, steps: str) -> SimpleNamespace:
    kv = [SimpleNamespace(key="steps", value=steps)]
    if run_id is not None:
        kv.append(SimpleNamespace(key="run_id", value=run_id))
    return SimpleNamespace(values=kv)


def status(name: str, run_id: str | None, **values) -> SimpleNamespace:
    kv = [SimpleNamespace(key=k, value=v) for k, v in values.items()]
    if run_id is not None:
        kv.append(SimpleNamespace(key="run_id", value=run_id))
    return SimpleNamespace(name=name, message="m", values=kv)


def test_only_the_runs_blocks_done_and_diagnostics_count():
    c = RunCollection(["dg1"], 20, run_id=RUN)
    frame = f"{RUN}/dg1/dq"
    assert not c.add("/dg1/plant_truth", block("beef/dg1/dq", truth_rows(range(10))))
    assert not c.add("/dg1/plant_truth", block("dg1/dq", truth_rows(range(10))))
    assert c.add("/dg1/plant_truth", block(frame, truth_rows(range(10))))
    assert c.add("/dg1/controller_status", block(frame, status_rows(range(10))))
    assert c.steps_recorded() == 10 and c.foreign == 2
    arr = SimpleNamespace(status=[status("/plant_sim", "beef", ready="true")])
    assert not c.add("/diagnostics", arr) and not c.is_ready("/plant_sim")
    arr = SimpleNamespace(status=[status("/plant_sim", RUN, ready="true")])
    assert c.add("/diagnostics", arr) and c.is_ready("/plant_sim")
    assert "/plant_sim" in c.seen_at
    assert not c.add("/plant/done", done("beef", "20")) and c.done is None
    assert not c.add("/plant/done", done(RUN, "0")) and c.done is None  # not the plant's
    assert c.add("/plant/done", done(RUN, "20")) and c.done_steps() == 20
    assert not c.complete()
    for k0 in (10,):
        c.add("/dg1/plant_truth", block(frame, truth_rows(range(k0, k0 + 10))))
        c.add("/dg1/controller_status", block(frame, status_rows(range(k0, k0 + 10))))
    assert c.complete() and c.foreign == 4 and c.bad == 1


def test_a_step_the_controller_never_answered_is_covered_by_the_plants_missed_flag():
    c = RunCollection(["dg1"], 10, run_id=RUN)
    frame = f"{RUN}/dg1/dq"
    c.add("/dg1/plant_truth", block(frame, truth_rows(range(10), missed={4})))
    c.add("/dg1/controller_status", block(frame, status_rows([0, 1, 2, 3, 5, 6, 7, 8, 9])))
    c.add("/plant/done", done(RUN, "10"))
    assert c.steps_recorded() == 10 and c.complete()
    assert c.status_steps == {"dg1": 9} and c.truth_steps == {"dg1": 10}


@pytest.mark.parametrize(
    "names, values",
    [
        (["k[0]", "x[0,0]"], [0.0, 1.0]),  # not the topic's rows
        (["step[0]", "missed[0]"], [3.0, 1.0]),
        ([], []),
        (["step[0]"], [np.nan]),
        (["a"], [1.0, 2.0]),  # names and values out of step
        (["x[99999999]"], [1.0]),
    ],
)
def test_malformed_blocks_are_counted_not_taken(names, values):
    c = RunCollection(["dg1"], 10, run_id=RUN)
    msg = SimpleNamespace(
        header=SimpleNamespace(frame_id=f"{RUN}/dg1/dq"), name=names, position=values
    )
    assert not c.add("/dg1/plant_truth", msg) and not c.add("/dg1/controller_status", msg)
    assert c.bad == 2 and c.steps_recorded() == 0 and not c.truth_msgs["dg1"]


def test_the_first_block_of_a_step_stays_and_steps_outside_the_run_are_refused():
    c = RunCollection(["dg1"], 10, run_id=RUN)
    frame = f"{RUN}/dg1/dq"
    first = block(frame, truth_rows(range(5)))
    assert c.add("/dg1/plant_truth", first)
    assert c.add("/dg1/plant_truth", block(frame, truth_rows(range(5), missed={0})))
    assert c.truth_msgs["dg1"][0] is first and c._missed["dg1"] == set()
    assert not c.add("/dg1/plant_truth", block(frame, truth_rows(range(8, 12))))
    assert not c.add("/dg1/plant_truth", block(frame, truth_rows([3, 2])))


def test_from_a_bag_every_message_is_taken():
    """lrmpc-report's reader: no run id, frames of any run, a done of any count."""
    c = RunCollection(["dg1"], 0)
    assert c.add("/dg1/plant_truth", block("whatever/dg1/dq", truth_rows(range(10))))
    assert c.add("/plant/done", done(None, "10")) and c.done_steps() == 10


def test_row_signature_is_numpys_shape_of_every_value():
    """codec.row_signature reads floats, ints and arrays directly (np.shape on a float
    costs an array); every kind of value a row can hold gets np.shape's answer."""
    row = {
        "f": 1.5,
        "nan": float("nan"),
        "i": 3,
        "b": True,
        "f64": np.float64(2.0),
        "i64": np.int64(4),
        "bool_": np.bool_(False),
        "a0": np.array(1.0),
        "a1": np.zeros(3),
        "a2": np.zeros((2, 4)),
        "list": [1.0, 2.0],
        "none": None,
    }
    assert codec.row_signature(row) == tuple((k, np.shape(v)) for k, v in row.items())
