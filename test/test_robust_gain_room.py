"""tube.robust_gain with ``support_limit``: the tube made to fit a given room.

A double integrator (T = 0.1) whose input gain is uncertain by +-20 % (two vertices),
W a box; K = [k1, k2]. The objective trades the tube's support in x_1 against a cost on
the gain's size, so the unconstrained optimum leaves support to spare; a limit below it
must be met, at a higher gain cost, with the vertices still inside rho_max.
"""

from __future__ import annotations

import numpy as np
import pytest

from lrmpc_ros.tube.robust_gain import VertexModels, robust_gain, tube_support

T = 0.1
A = np.array([[1.0, T], [0.0, 1.0]])
B = np.array([[0.5 * T**2], [T]])
G0 = np.eye(2)
HW = np.array([0.01, 0.05])
D = np.array([1.0, 0.0])


def _vertices():
    return [VertexModels.plain([(A, B * scale) for scale in (0.8, 1.2)])]


def _search(**kw):
    return robust_gain(
        A,
        B,
        _vertices(),
        G0,
        HW,
        D,
        lambda th: np.asarray(th, dtype=float).reshape(1, 2),
        np.array([-1.0, -1.5]),
        0.95,
        extra_cost=lambda K: 0.05 * float(np.sum(K**2)),
        **kw,
    )


def test_a_limit_below_the_free_optimum_is_met_at_a_higher_gain_cost():
    free = _search()
    limited = _search(support_limit=0.8 * free.support)
    assert limited.support <= 0.8 * free.support * (1 + 1e-3)
    assert limited.extra > free.extra
    assert limited.worst_rho <= 0.95 + 1e-3
    # the support reported is the tube's, recomputed independently
    K = limited.K
    assert limited.support == pytest.approx(tube_support(A + B @ K, G0, HW, D), rel=1e-12)


def test_a_limit_above_the_free_optimum_changes_nothing():
    free = _search()
    same = _search(support_limit=2.0 * free.support)
    assert np.array_equal(free.K, same.K)


@pytest.mark.parametrize("limit", [0.0, -1.0, float("inf"), float("nan")])
def test_a_bad_limit_is_named(limit):
    with pytest.raises(ValueError, match="support_limit"):
        _search(support_limit=limit)


def test_the_room_can_hold_another_tube_than_the_one_minimised():
    """``room_hw``: the search minimises the tube of HW but keeps the tube of another W
    (wide in x_1, where HW is wide in x_2) inside the limit; the limit is met at a
    higher gain cost, and both supports are reported for the K found."""
    room_hw = np.array([0.05, 0.01])
    free = _search(room_hw=room_hw)
    assert free.room_support == pytest.approx(
        tube_support(A + B @ free.K, G0, room_hw, D), rel=1e-12
    )
    limit = 0.8 * free.room_support
    assert limit > free.support  # a limit on the minimised tube alone would not bind
    limited = _search(support_limit=limit, room_hw=room_hw)
    assert limited.room_support <= limit * (1 + 1e-3)
    assert limited.extra > free.extra
    assert limited.worst_rho <= 0.95 + 1e-3
    assert limited.support == pytest.approx(tube_support(A + B @ limited.K, G0, HW, D), rel=1e-12)
    assert limited.room_support == pytest.approx(
        tube_support(A + B @ limited.K, G0, room_hw, D), rel=1e-12
    )
    assert _search(support_limit=limit).support == pytest.approx(free.support, rel=1e-6)


def test_room_hw_of_another_shape_is_named():
    with pytest.raises(ValueError, match="room_hw"):
        _search(support_limit=1.0, room_hw=np.ones(3))
