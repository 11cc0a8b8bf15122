"""Convex sets for tube MPC: boxes, H-polytopes, zonotopes, support functions.

Notation of the paper: the disturbance set W, the tube cross-section S_K (eq. (W)),
the tightened sets X (-) S_K and U (-) K S_K (eq. (constraints)).

* :class:`Box`        ``{x : lo <= x <= hi}`` (components may be infinite).
* :class:`Polytope`   H-representation ``{x : F x <= f}``.
* :class:`Zonotope`   ``{c + G xi : ||xi||_inf <= 1}``; its support function
  ``h(d) = d^T c + ||G^T d||_1`` is exact and costs one mat-vec, which is why the
  tube S_K is kept as a zonotope.

The support function of a set Z is ``h_Z(d) = max_{z in Z} d^T z``. The Pontryagin
difference of a polytope ``{F x <= f}`` and a compact set Z is exactly
``{F x <= f - h_Z(F_i)}`` row by row, which is how every constraint is tightened.

Everything here is offline machinery (LPs via ``scipy.optimize.linprog``); the per-step
loop of the controller only uses precomputed matrices.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

__all__ = [
    "Box",
    "Polytope",
    "Zonotope",
    "as_array",
    "minkowski_sum",
    "pontryagin_difference",
]


def as_array(value, name: str, shape=None, *, allow_inf: bool = False) -> np.ndarray:
    """``np.asarray(value, float)`` with a shape check and a finiteness check.

    Raises ``ValueError`` naming ``name`` on a wrong shape or on NaN (and on +-inf
    unless ``allow_inf``). ``shape`` entries may be ``None`` (any size).
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    if shape is not None:
        if arr.ndim != len(shape) or any(
            s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)
        ):
            want = tuple("any" if s is None else s for s in shape)
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN")
    if not allow_inf and not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


class Box:
    """Axis-aligned box ``{x : lo <= x <= hi}``; infinite bounds allowed.

    Build from bounds (``Box(lo, hi)``) or from a centre and half-widths
    (``Box.from_centre(c, h)``), the form used for W_1 and W_2.
    """

    def __init__(self, lo, hi):
        lo = as_array(lo, "lo", (None,), allow_inf=True)
        hi = as_array(hi, "hi", (lo.shape[0],), allow_inf=True)
        if (lo > hi).any():
            raise ValueError(f"Box needs lo <= hi, got lo={lo}, hi={hi}")
        if np.isposinf(lo).any() or np.isneginf(hi).any():
            raise ValueError("Box bounds: lo must not be +inf and hi must not be -inf")
        self.lo = lo
        self.hi = hi

    @classmethod
    def from_centre(cls, centre, halfwidths) -> Box:
        c = as_array(centre, "centre", (None,))
        h = as_array(halfwidths, "halfwidths", (c.shape[0],), allow_inf=True)
        if (h < 0).any():
            raise ValueError(f"halfwidths must be >= 0, got {h}")
        return cls(c - h, c + h)

    @classmethod
    def symmetric(cls, bound) -> Box:
        """``{|x_i| <= bound_i}``."""
        b = as_array(bound, "bound", (None,), allow_inf=True)
        return cls.from_centre(np.zeros_like(b), b)

    @property
    def dim(self) -> int:
        return self.lo.shape[0]

    @property
    def centre(self) -> np.ndarray:
        """Midpoint; for a half-infinite component the finite bound, else 0."""
        lo_f, hi_f = np.isfinite(self.lo), np.isfinite(self.hi)
        with np.errstate(invalid="ignore"):
            mid = 0.5 * (self.lo + self.hi)
        return np.where(lo_f & hi_f, mid, np.where(lo_f, self.lo, np.where(hi_f, self.hi, 0.0)))

    @property
    def halfwidths(self) -> np.ndarray:
        return 0.5 * (self.hi - self.lo)

    @property
    def is_bounded(self) -> bool:
        return bool(np.isfinite(self.lo).all() and np.isfinite(self.hi).all())

    def support(self, d) -> np.ndarray:
        """h(d) for one direction (n,) or many (k, n); +inf where unbounded."""
        d = np.atleast_2d(np.asarray(d, dtype=float))
        with np.errstate(invalid="ignore"):
            pos = np.where(d > 0, d * self.hi, 0.0)
            neg = np.where(d < 0, d * self.lo, 0.0)
        out = (pos + neg).sum(axis=1)
        return out

    def contains(self, x, tol: float = 0.0) -> bool:
        x = np.asarray(x, dtype=float)
        return bool((x >= self.lo - tol).all() and (x <= self.hi + tol).all())

    def to_polytope(self) -> Polytope:
        """H-representation with the finite bounds only."""
        n = self.dim
        F = np.vstack([np.eye(n), -np.eye(n)])
        f = np.concatenate([self.hi, -self.lo])
        keep = np.isfinite(f)
        return Polytope(F[keep], f[keep])

    def to_zonotope(self) -> Zonotope:
        if not self.is_bounded:
            raise ValueError("an unbounded Box has no zonotope form")
        return Zonotope(self.centre, np.diag(self.halfwidths))

    def __repr__(self) -> str:
        return f"Box(lo={self.lo!r}, hi={self.hi!r})"


class Polytope:
    """H-polytope ``{x : F x <= f}`` (possibly unbounded polyhedron)."""

    def __init__(self, F, f):
        F = as_array(F, "F", (None, None))
        f = as_array(f, "f", (F.shape[0],), allow_inf=True)
        if np.isneginf(f).any():
            raise ValueError("f must not contain -inf (the set would be empty)")
        keep = np.isfinite(f)
        self.F = F[keep]
        self.f = f[keep]
        self._dim = F.shape[1]

    @property
    def dim(self) -> int:
        return self._dim

    def support(self, d) -> np.ndarray:
        """h(d) by LP for each row of d; +inf if unbounded, -inf if the set is empty."""
        d = np.atleast_2d(np.asarray(d, dtype=float))
        out = np.empty(d.shape[0])
        bounds = [(None, None)] * self.dim
        for i, di in enumerate(d):
            res = linprog(-di, A_ub=self.F, b_ub=self.f, bounds=bounds, method="highs")
            if res.status == 0:
                out[i] = -res.fun
            elif res.status == 3:
                out[i] = np.inf
            elif res.status == 2:
                out[i] = -np.inf
            else:
                raise RuntimeError(f"support LP failed: {res.message}")
        return out

    def contains(self, x, tol: float = 1e-9) -> bool:
        x = np.asarray(x, dtype=float)
        return bool((self.F @ x <= self.f + tol).all())

    def is_empty(self) -> bool:
        res = linprog(
            np.zeros(self.dim),
            A_ub=self.F,
            b_ub=self.f,
            bounds=[(None, None)] * self.dim,
            method="highs",
        )
        return res.status == 2

    def chebyshev_centre(self):
        """(centre, radius) of the largest inscribed Euclidean ball (LP)."""
        norms = np.linalg.norm(self.F, axis=1)
        c = np.zeros(self.dim + 1)
        c[-1] = -1.0
        A_ub = np.hstack([self.F, norms[:, None]])
        bounds = [(None, None)] * self.dim + [(0.0, None)]
        res = linprog(c, A_ub=A_ub, b_ub=self.f, bounds=bounds, method="highs")
        if res.status == 3:
            # unbounded radius: the set contains arbitrarily large balls; cap the radius
            bounds[-1] = (0.0, 1.0)
            res = linprog(c, A_ub=A_ub, b_ub=self.f, bounds=bounds, method="highs")
        if res.status != 0:
            raise ValueError("Polytope is empty (no Chebyshev centre)")
        return res.x[:-1], res.x[-1]

    def remove_redundant(self, tol: float = 1e-9) -> Polytope:
        """Drop rows implied by the others (one LP per row)."""
        F, f = self.F, self.f
        # normalise and deduplicate first
        norms = np.linalg.norm(F, axis=1)
        nz = norms > 0
        if (~nz).any() and (f[~nz] < 0).any():
            return Polytope(F, f)  # empty set; leave as is
        F, f = F[nz] / norms[nz, None], f[nz] / norms[nz]
        _, idx = np.unique(np.round(np.hstack([F, f[:, None]]), 12), axis=0, return_index=True)
        idx = np.sort(idx)
        F, f = F[idx], f[idx]
        keep = np.ones(F.shape[0], dtype=bool)
        bounds = [(None, None)] * self.dim
        for i in range(F.shape[0]):
            keep[i] = False
            if not keep.any():
                keep[i] = True
                continue
            fi = f.copy()
            fi[i] = f[i] + 1.0  # relax row i, keep it bounded for the LP
            A_ub = np.vstack([F[keep], F[i]])
            b_ub = np.concatenate([f[keep], [fi[i]]])
            res = linprog(-F[i], A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
            if res.status == 0 and -res.fun <= f[i] + tol:
                continue  # redundant: stays removed
            keep[i] = True
        return Polytope(F[keep], f[keep])

    def __repr__(self) -> str:
        return f"Polytope({self.F.shape[0]} rows in R^{self.dim})"


class Zonotope:
    """``Z = {c + G xi : ||xi||_inf <= 1}``, centre ``c`` (n,), generators ``G`` (n, p)."""

    def __init__(self, centre, generators):
        c = as_array(centre, "centre", (None,))
        G = as_array(generators, "generators", (c.shape[0], None))
        self.c = c
        self.G = G

    @property
    def dim(self) -> int:
        return self.c.shape[0]

    @property
    def order(self) -> float:
        return self.G.shape[1] / max(self.dim, 1)

    def support(self, d) -> np.ndarray:
        """Exact h_Z(d) = d^T c + ||G^T d||_1 for (n,) or (k, n) directions."""
        d = np.atleast_2d(np.asarray(d, dtype=float))
        return d @ self.c + np.abs(d @ self.G).sum(axis=1)

    def interval_hull(self) -> Box:
        """Smallest box containing Z: c +- sum_j |G_ij|."""
        h = np.abs(self.G).sum(axis=1)
        return Box(self.c - h, self.c + h)

    def linear_map(self, M) -> Zonotope:
        M = np.asarray(M, dtype=float)
        return Zonotope(M @ self.c, M @ self.G)

    def scaled(self, alpha: float) -> Zonotope:
        return Zonotope(alpha * self.c, alpha * self.G)

    def __add__(self, other: Zonotope) -> Zonotope:
        return minkowski_sum(self, other)

    def reduce_outer(self, max_generators: int) -> Zonotope:
        """Outer approximation with at most ``max_generators`` (>= n) generators.

        Keeps the ``max_generators - n`` generators of largest ``||g||_1 - ||g||_inf``
        and replaces the rest by their interval hull (n axis-aligned generators): the
        result contains Z (Girard's box reduction), so a tightening computed with it
        stays safe.
        """
        n, p = self.G.shape
        if max_generators < n:
            raise ValueError(f"max_generators must be >= dim={n}, got {max_generators}")
        if p <= max_generators:
            return Zonotope(self.c, self.G.copy())
        score = np.abs(self.G).sum(axis=0) - np.abs(self.G).max(axis=0)
        order = np.argsort(score)[::-1]
        keep = order[: max_generators - n]
        rest = order[max_generators - n :]
        box = np.diag(np.abs(self.G[:, rest]).sum(axis=1))
        return Zonotope(self.c, np.hstack([self.G[:, keep], box]))

    def drop_zero_generators(self, tol: float = 0.0) -> Zonotope:
        keep = np.abs(self.G).max(axis=0) > tol
        return Zonotope(self.c, self.G[:, keep])

    def contains(self, x, tol: float = 1e-9) -> bool:
        """Exact membership by LP: exists xi, |xi| <= 1, G xi = x - c (up to tol)."""
        x = np.asarray(x, dtype=float)
        p = self.G.shape[1]
        if p == 0:
            return bool(np.allclose(x, self.c, atol=tol))
        # minimise t s.t. |G xi - (x - c)| <= t, |xi| <= 1; member iff t <= tol
        n = self.dim
        cost = np.zeros(p + 1)
        cost[-1] = 1.0
        r = x - self.c
        A_ub = np.vstack(
            [
                np.hstack([self.G, -np.ones((n, 1))]),
                np.hstack([-self.G, -np.ones((n, 1))]),
            ]
        )
        b_ub = np.concatenate([r, -r])
        bounds = [(-1.0, 1.0)] * p + [(0.0, None)]
        res = linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if res.status != 0:
            raise RuntimeError(f"membership LP failed: {res.message}")
        return bool(res.fun <= tol)

    def sample(self, k: int, rng: np.random.Generator, vertices: bool = False) -> np.ndarray:
        """k points of Z: uniform xi in [-1, 1]^p, or random sign vectors (vertex candidates)."""
        p = self.G.shape[1]
        if vertices:
            xi = rng.choice([-1.0, 1.0], size=(k, p))
        else:
            xi = rng.uniform(-1.0, 1.0, size=(k, p))
        return self.c + xi @ self.G.T

    def __repr__(self) -> str:
        return f"Zonotope(dim={self.dim}, generators={self.G.shape[1]})"


def minkowski_sum(*zonotopes: Zonotope) -> Zonotope:
    """Exact Minkowski sum of zonotopes: centres add, generator lists concatenate."""
    if not zonotopes:
        raise ValueError("minkowski_sum needs at least one zonotope")
    n = zonotopes[0].dim
    for z in zonotopes:
        if z.dim != n:
            raise ValueError("minkowski_sum: dimension mismatch")
    c = sum(z.c for z in zonotopes)
    G = np.hstack([z.G for z in zonotopes])
    return Zonotope(c, G)


def pontryagin_difference(P, Z):
    """P (-) Z = {x : x + z in P for all z in Z}, exact for P a Box or Polytope.

    ``Z`` is anything with a ``support`` method (Zonotope, Box, Polytope). For a
    polytope ``{F x <= f}`` the result is ``{F x <= f - h_Z(F_i)}``; for a box the
    bounds move by ``h_Z(e_i)`` and ``h_Z(-e_i)``.
    """
    if isinstance(P, Box):
        n = P.dim
        up = Z.support(np.eye(n))
        dn = Z.support(-np.eye(n))
        return Box(P.lo + dn, P.hi - up)
    if isinstance(P, Polytope):
        return Polytope(P.F, P.f - Z.support(P.F))
    raise TypeError(f"pontryagin_difference: unsupported set type {type(P).__name__}")
