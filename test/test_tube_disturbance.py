"""W = E W_1 (+) W_2 and the parametric bound L_2 on w_2."""

import itertools

import numpy as np
import pytest

from lrmpc_ros.model import delay_augmented_model
from lrmpc_ros.tube import (
    Box,
    BoxDisturbance,
    box_vertices,
    parametric_bound,
    parametric_bound_polytope,
)


def test_parametric_bound_is_exact_over_boxes():
    rng = np.random.default_rng(0)
    n, m, q = 3, 2, 1
    A, B, E = rng.normal(size=(n, n)), rng.normal(size=(n, m)), rng.normal(size=(n, q))
    models = [
        (
            A + 0.05 * rng.normal(size=(n, n)),
            B + 0.05 * rng.normal(size=(n, m)),
            E + 0.05 * rng.normal(size=(n, q)),
        )
        for _ in range(3)
    ]
    xb, ub, wb = Box([-1, 0, 2], [1, 3, 2.5]), Box([-2, -1], [0, 1]), Box([-0.5], [1.5])
    L2 = parametric_bound(A, B, E, models, xb, ub, wb)
    # brute force over all vertices of the product box (a linear map peaks at a vertex)
    V = box_vertices(np.concatenate([xb.lo, ub.lo, wb.lo]), np.concatenate([xb.hi, ub.hi, wb.hi]))
    brute = np.zeros(n)
    for Ai, Bi, Ei in models:
        Dm = np.hstack([Ai - A, Bi - B, Ei - E])
        brute = np.maximum(brute, np.abs(V @ Dm.T).max(axis=0))
    np.testing.assert_allclose(L2, brute, rtol=1e-12)
    # and random interior points never exceed it
    Z = rng.uniform(V.min(axis=0), V.max(axis=0), size=(1000, V.shape[1]))
    for Ai, Bi, Ei in models:
        w2 = Z @ np.hstack([Ai - A, Bi - B, Ei - E]).T
        assert (np.abs(w2) <= L2 + 1e-12).all()
    # the polytope version agrees on a box
    P = Box(V.min(axis=0), V.max(axis=0)).to_polytope()
    np.testing.assert_allclose(parametric_bound_polytope(A, B, E, models, P), L2, rtol=1e-7)


def test_delay_model_bound_vanishes_on_the_stored_input():
    R, L, C, w, T, d = 1.5e-3, 100e-6, 100e-6, 2 * np.pi * 60, 250e-6, 202e-6
    nom = delay_augmented_model(R, L, C, w, T, d)
    models = [
        delay_augmented_model(R * (1 + a), L * (1 + b), C * (1 + c), w, T, d)
        for a, b, c in itertools.product((-0.1, 0.1), (-0.2, 0.2), (-0.1, 0.1))
    ]
    xb = Box([440, -50, -100, -400, 400, -100], [540, 50, 700, 400, 600, 100])
    L2 = parametric_bound(
        nom.A, nom.B, nom.E, models, xb, Box([400, -100], [600, 100]), Box([0, -300], [600, 300])
    )
    assert L2.shape == (6,)
    assert (L2[4:] == 0).all()  # u(k-1) states: exact, no parametric error
    assert (L2[:4] > 100).all()  # the paper's 10/20 % over boxes: large (docs/tube.md)


def test_box_disturbance_directions_and_validation():
    E = np.array([[1.0], [0.5], [0.0]])
    d = BoxDisturbance([2.0], w1_centre=[1.0], L2=[0.1, 0.0, 0.2])
    G0, hw, c = d.directions(E)
    assert G0.shape == (3, 4)
    np.testing.assert_allclose(hw, [2.0, 0.1, 0.0, 0.2])
    np.testing.assert_allclose(c, [1.0, 0.5, 0.0])
    Z = d.zonotope(E)
    np.testing.assert_allclose(Z.interval_hull().hi, [1 + 2 + 0.1, 0.5 + 1.0, 0.2])
    with pytest.raises(ValueError, match="w1_halfwidths"):
        BoxDisturbance([-1.0])
    with pytest.raises(ValueError, match="L2"):
        BoxDisturbance([1.0], L2=[-1.0, 0, 0]).L2_vector(3)
    with pytest.raises(ValueError, match="u_box"):
        parametric_bound(
            np.eye(2),
            np.ones((2, 1)),
            np.ones((2, 1)),
            [(np.eye(2),) * 3],
            Box([0, 0], [1, 1]),
            Box([0, 0], [1, 1]),
            Box([0], [1]),
        )
