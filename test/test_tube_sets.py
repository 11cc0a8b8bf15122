"""Sets of lrmpc_ros.tube: support functions, Minkowski sum, Pontryagin difference."""

import itertools

import numpy as np
import pytest

from lrmpc_ros.tube import Box, Polytope, Zonotope, minkowski_sum, pontryagin_difference


def _vertices(Z):
    """All 2^p points c + G s, s in {-1, 1}^p (includes every vertex)."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=Z.G.shape[1])))
    return Z.c + signs @ Z.G.T


def test_zonotope_support_equals_vertex_maximum():
    rng = np.random.default_rng(0)
    Z = Zonotope(rng.normal(size=3), rng.normal(size=(3, 6)))
    V = _vertices(Z)
    D = rng.normal(size=(50, 3))
    np.testing.assert_allclose(Z.support(D), (D @ V.T).max(axis=1), rtol=1e-12, atol=1e-12)


def test_zonotope_support_equals_lp_on_polytope_of_its_vertices_hull():
    # unit square as zonotope vs. as box vs. as polytope
    Z = Zonotope([1.0, -2.0], np.diag([0.5, 3.0]))
    B = Box([0.5, -5.0], [1.5, 1.0])
    P = B.to_polytope()
    D = np.array([[1.0, 0.0], [0.0, -1.0], [1.0, 2.0], [-3.0, 0.5]])
    np.testing.assert_allclose(Z.support(D), B.support(D), atol=1e-12)
    np.testing.assert_allclose(Z.support(D), P.support(D), atol=1e-9)


def test_minkowski_sum_support_is_additive():
    rng = np.random.default_rng(1)
    Z1 = Zonotope(rng.normal(size=4), rng.normal(size=(4, 3)))
    Z2 = Zonotope(rng.normal(size=4), rng.normal(size=(4, 5)))
    S = minkowski_sum(Z1, Z2)
    D = rng.normal(size=(20, 4))
    np.testing.assert_allclose(S.support(D), Z1.support(D) + Z2.support(D), rtol=1e-12)
    assert (Z1 + Z2).G.shape == (4, 8)


def test_pontryagin_difference_box_and_polytope():
    X = Box([-1.0, -2.0], [3.0, 2.0])
    S = Zonotope([0.1, 0.0], np.array([[0.2, 0.1], [0.0, 0.3]]))
    Xb = pontryagin_difference(X, S)
    # exact: lo + h_S(-e_i), hi - h_S(e_i)
    np.testing.assert_allclose(Xb.hi, [3.0 - 0.4, 2.0 - 0.3])
    np.testing.assert_allclose(Xb.lo, [-1.0 + 0.2, -2.0 + 0.3])
    Xp = pontryagin_difference(X.to_polytope(), S)
    # every point of Xb plus every vertex of S lies in X
    rng = np.random.default_rng(2)
    pts = rng.uniform(Xb.lo, Xb.hi, size=(200, 2))
    for v in _vertices(S):
        assert all(X.contains(p + v, tol=1e-12) for p in pts)
    for p in pts:
        assert Xp.contains(p, tol=1e-12)
    # and the difference is maximal: pushing a face outwards breaks containment
    p = np.array([Xb.hi[0] + 1e-6, 0.0])
    assert not all(X.contains(p + v) for v in _vertices(S))


def test_reduce_outer_contains_original():
    rng = np.random.default_rng(3)
    Z = Zonotope(np.zeros(3), rng.normal(size=(3, 20)))
    R = Z.reduce_outer(6)
    assert R.G.shape[1] == 6
    D = rng.normal(size=(500, 3))
    assert (R.support(D) >= Z.support(D) - 1e-12).all()


def test_interval_hull_and_membership():
    Z = Zonotope([0.0, 0.0], np.array([[1.0, 1.0], [0.0, 1.0]]))
    hull = Z.interval_hull()
    np.testing.assert_allclose(hull.hi, [2.0, 1.0])
    assert Z.contains([2.0, 1.0])
    assert Z.contains([0.0, 0.0])
    assert not Z.contains([2.0, -1.0])  # a hull corner that is not in Z
    assert not Z.contains([2.01, 1.0])


def test_polytope_helpers():
    P = Polytope(np.vstack([np.eye(2), -np.eye(2), [[1.0, 1.0]]]), [1, 1, 1, 1, 5.0])
    R = P.remove_redundant()
    assert R.F.shape[0] == 4
    c, rad = P.chebyshev_centre()
    np.testing.assert_allclose(c, [0, 0], atol=1e-9)
    assert rad == pytest.approx(1.0)
    assert not P.is_empty()
    assert Polytope(np.array([[1.0], [-1.0]]), [-1.0, -1.0]).is_empty()


def test_validation_names_the_argument():
    with pytest.raises(ValueError, match="lo"):
        Box([np.nan], [1.0])
    with pytest.raises(ValueError, match="hi"):
        Box([0.0, 0.0], [1.0])
    with pytest.raises(ValueError, match="generators"):
        Zonotope([0.0, 0.0], np.ones((3, 2)))
    with pytest.raises(ValueError, match="halfwidths"):
        Box.from_centre([0.0], [-1.0])
