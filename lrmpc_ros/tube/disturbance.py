"""Disturbance description W = E W_1 (+) W_2 (eq. (ModelDisc), (distsethat)).

The model is ``x+ = A x + B u + E w_1 + w_2`` with

* ``w_1`` in w-space (the load current in the paper): ``w_1 - w_bar in W_1``, a box of
  centre ``w1_centre`` and half-widths ``w1_halfwidths`` around the feed-forward
  ``w_bar`` that the nominal model uses (``w_bar = 0`` is the paper's literal nominal
  model, eq. (NominalModel); ``w_bar`` = GP mean for LRMPC). For RMPC the half-widths
  are the worst case; for LRMPC (eq. (distsethat)) they are the GP radius + Delta mu
  and change every step.
* ``w_2`` in x-space (parametric error): ``|w_2,i| <= L2_i`` (paper: ||w_2||_inf <= L_2;
  a per-component bound vector is allowed).

``parametric_bound`` derives L2 from perturbed models, see docs/tube.md.
:class:`MembershipTest` says whether a realised disturbance lies in W(hw) (the
w_coverage of a run), by a precomputed H-representation: one mat-vec per step.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from lrmpc_ros.tube.sets import Box, Polytope, Zonotope, as_array

__all__ = [
    "BoxDisturbance",
    "MembershipTest",
    "box_vertices",
    "parametric_bound",
    "parametric_bound_polytope",
]


@dataclass(frozen=True)
class BoxDisturbance:
    """W = E Box(w1_centre, w1_halfwidths) (+) Box(0, L2).

    ``w1_halfwidths`` is the reference (design) value: the tube's s and alpha are chosen
    for it, but the per-step half-widths of LRMPC may be anything >= 0 (the bound of
    ``ParametricMRPI`` is valid for every non-negative half-width vector).
    """

    w1_halfwidths: np.ndarray
    w1_centre: np.ndarray | None = None
    L2: np.ndarray | float | None = None

    def __post_init__(self):
        h = as_array(self.w1_halfwidths, "w1_halfwidths", (None,))
        if (h < 0).any():
            raise ValueError(f"w1_halfwidths must be >= 0, got {h}")
        c = (
            np.zeros_like(h)
            if self.w1_centre is None
            else as_array(self.w1_centre, "w1_centre", (h.shape[0],))
        )
        object.__setattr__(self, "w1_halfwidths", h)
        object.__setattr__(self, "w1_centre", c)

    @property
    def q(self) -> int:
        return self.w1_halfwidths.shape[0]

    def L2_vector(self, n: int) -> np.ndarray:
        if self.L2 is None:
            return np.zeros(n)
        L2 = np.asarray(self.L2, dtype=float)
        if L2.ndim == 0:
            L2 = np.full(n, float(L2))
        L2 = as_array(L2, "L2", (n,))
        if (L2 < 0).any():
            raise ValueError(f"L2 must be >= 0, got {L2}")
        return L2

    def directions(self, E) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G0, hw_ref, c_W): W = c_W (+) G0 diag(hw) [-1, 1]^p, hw = [w1_halfwidths; L2].

        ``G0 = [E, I_n]`` (p = q + n generator directions per unit half-width) and
        ``c_W = E w1_centre``.
        """
        E = as_array(E, "E", (None, self.q))
        n = E.shape[0]
        G0 = np.hstack([E, np.eye(n)])
        hw = np.concatenate([self.w1_halfwidths, self.L2_vector(n)])
        return G0, hw, E @ self.w1_centre

    def membership(self, E, tol: float = 1e-9) -> MembershipTest:
        """The test w in W(hw) for this W with disturbance matrix E (:class:`MembershipTest`)."""
        G0, hw, c = self.directions(E)
        return MembershipTest(G0, c, hw, self.q, tol)

    def zonotope(self, E, w1_halfwidths=None, w2_halfwidths=None) -> Zonotope:
        """W as a zonotope (for checks and plots), optionally with other half-widths."""
        G0, hw, c = self.directions(E)
        hw = hw.copy()
        if w1_halfwidths is not None:
            hw[: self.q] = as_array(w1_halfwidths, "w1_halfwidths", (self.q,))
        if w2_halfwidths is not None:
            hw[self.q :] = as_array(w2_halfwidths, "w2_halfwidths", hw[self.q :].shape)
        return Zonotope(c, G0 * hw[None, :]).drop_zero_generators()


class MembershipTest:
    """w in W(hw) = c (+) G0 diag(hw) [-1, 1]^p, exactly, for every hw >= 0 in one mat-vec.

    Generators with a fixed half-width of 0 are left out. The rows of R^n that no other
    generator reaches must hold w_i = c_i (up to ``tol``); on the
    others (dimension d) W is a zonotope whose facet normals are among the normals of
    the (d-1)-subsets of its generator directions (they depend on the directions only,
    not on hw). With N those normals (both signs), w is in W iff
    ``N (w - c) <= |N G0| hw``: exact whenever the generators with hw_j > 0 span the d
    reached rows (else the test is only necessary). ``tol`` is relative to the scale of
    the design set. hw_ref: the design half-widths; the first q entries (W_1) and the
    L2 entries that are > 0 in the design can be replaced per call (a learned L2).
    """

    def __init__(self, G0, centre, hw_ref, q: int, tol: float = 1e-9):
        G0 = as_array(G0, "G0", (None, None))
        n, p = G0.shape
        self.centre = as_array(centre, "centre", (n,))
        self.hw_ref = as_array(hw_ref, "hw_ref", (p,))
        self.q = int(q)
        self.tol = float(tol)
        # fixed half-widths that are 0 (e.g. L2 on the stored input) drop their generator
        self._cols = (np.arange(p) < self.q) | (self.hw_ref > 0)
        G = G0[:, self._cols]
        self._reached = np.abs(G).max(axis=1) > 0
        G = G[self._reached]
        normals = _facet_normals(G)
        self._N = np.vstack([normals, -normals])
        NG = np.abs(self._N @ G)
        # h_W(N) = |N G_1| h_1 + |N G_2| L2, so w in W iff
        # N r - |N G_1| h_1 - |N G_2| L2 <= atol: one product on [r_reached; h_1; L2_gen]
        NG1, NG2 = NG[:, : self.q], NG[:, self.q :]
        self._stacked = np.hstack([self._N, -NG1, -NG2])
        self._unreached = np.flatnonzero(~self._reached).tolist()
        # integer indices: cheaper than boolean masks in the per-step test
        self._reached_rows = np.flatnonzero(self._reached)
        self._l2_rows = np.flatnonzero(self._cols[self.q :])  # the L2 entries with a generator
        self._w1_ref = self.hw_ref[: self.q].copy()
        self._l2_ref = self.hw_ref[self.q :][self._l2_rows]
        h_ref = NG2 @ self._l2_ref + NG1 @ self._w1_ref
        self._atol = self.tol * max(float(np.max(h_ref)), 1.0)

    def contains(self, w, w1_halfwidths=None, w2_halfwidths=None) -> bool:
        """Whether w is in W(hw), hw = [w1_halfwidths; L2] (the design values if None;
        w2_halfwidths must be 0 where the design L2 is 0)."""
        r = np.asarray(w, dtype=float) - self.centre
        if self._unreached:
            r_list = r.tolist()
            if max(abs(r_list[i]) for i in self._unreached) > self._atol:
                return False
        w1 = self._w1_ref if w1_halfwidths is None else np.asarray(w1_halfwidths, dtype=float)
        l2 = (
            self._l2_ref
            if w2_halfwidths is None
            else np.asarray(w2_halfwidths, dtype=float)[self._l2_rows]
        )
        v = np.concatenate([r[self._reached_rows], w1, l2])
        return float((self._stacked @ v).max()) <= self._atol


def _facet_normals(G) -> np.ndarray:
    """Unit normals of the hyperplanes spanned by (d-1)-subsets of the columns of G (d, p)
    that have rank d - 1 (duplicates left in: harmless)."""
    d, p = G.shape
    if d == 1:
        return np.ones((1, 1))
    out = []
    for cols in itertools.combinations(range(p), d - 1):
        sub = G[:, cols]
        u, sv, _ = np.linalg.svd(sub, full_matrices=True)
        if sv.size == d - 1 and sv[-1] > 1e-12 * max(sv[0], 1e-300):
            out.append(u[:, -1])
    if not out:
        raise ValueError("G0 must span the rows it reaches (no facet normal found)")
    return np.array(out)


def box_vertices(lo, hi) -> np.ndarray:
    """All 2^d vertices of the box [lo, hi] (rows), e.g. of a parameter box."""
    lo = as_array(lo, "lo", (None,))
    hi = as_array(hi, "hi", (lo.shape[0],))
    return np.array(
        [
            np.where(np.array(s, dtype=bool), hi, lo)
            for s in itertools.product((0, 1), repeat=lo.shape[0])
        ]
    )


def _model_triplet(mdl, n, m, q, k):
    if hasattr(mdl, "A"):
        Ai, Bi, Ei = mdl.A, mdl.B, mdl.E
    else:
        Ai, Bi, Ei = mdl
    Ai = as_array(Ai, f"models[{k}].A", (n, n))
    Bi = as_array(Bi, f"models[{k}].B", (n, m))
    Ei = as_array(Ei, f"models[{k}].E", (n, q))
    return Ai, Bi, Ei


def _box_terms(D, box: Box, name):
    """(D c, |D| h) with 0 * inf = 0 (a zero column is harmless on an unbounded axis)."""
    c = box.centre
    h = box.halfwidths
    absD = np.abs(D)
    if not np.isfinite(h).all():
        used = (absD[:, ~np.isfinite(h)] > 0).any()
        if used:
            raise ValueError(f"{name} is unbounded on an axis the perturbation acts on")
        h = np.where(np.isfinite(h), h, 0.0)
        c = np.where(np.isfinite(c), c, 0.0)
    return D @ c, absD @ h


def parametric_bound(A, B, E, models, x_box: Box, u_box: Box, w_box: Box) -> np.ndarray:
    """Per-component bound L2 on w_2 = (A_i - A) x + (B_i - B) u + (E_i - E) w.

    For each model i (a ``(A_i, B_i, E_i)`` tuple or an object with ``A, B, E``) and
    x, u, w ranging over their boxes, the exact maximum of |w_2,j| is

        |dA_i c_x + dB_i c_u + dE_i c_w|_j + (|dA_i| h_x + |dB_i| h_u + |dE_i| h_w)_j

    (c centre, h half-widths: a linear function over a box is maximised at a vertex,
    coordinate by coordinate). The result is the maximum over the models. It is exact
    for the given finite model set; whether that set covers a whole parameter box
    (e.g. its vertices) depends on how the matrices depend on the parameters - for the
    ZOH-discretised LC filter they are not affine, so add interior grid points and/or
    a safety factor (docs/tube.md).
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    E = as_array(E, "E", (n, None))
    m, q = B.shape[1], E.shape[1]
    for name, box, dim in (("x_box", x_box, n), ("u_box", u_box, m), ("w_box", w_box, q)):
        if not isinstance(box, Box) or box.dim != dim:
            raise ValueError(f"{name} must be a Box of dimension {dim}")
    models = list(models)
    if not models:
        raise ValueError("models must contain at least one perturbed model")
    L2 = np.zeros(n)
    for k, mdl in enumerate(models):
        Ai, Bi, Ei = _model_triplet(mdl, n, m, q, k)
        cx, hx = _box_terms(Ai - A, x_box, "x_box")
        cu, hu = _box_terms(Bi - B, u_box, "u_box")
        cw, hw = _box_terms(Ei - E, w_box, "w_box")
        L2 = np.maximum(L2, np.abs(cx + cu + cw) + hx + hu + hw)
    return L2


def parametric_bound_polytope(A, B, E, models, xuw_set: Polytope) -> np.ndarray:
    """Like :func:`parametric_bound`, but over a polytope of stacked ``z = [x; u; w]``.

    Boxes ignore correlations (e.g. that the inverter voltage stays close to the
    capacitor voltage, or the capacitor current ``i_f - i_o`` stays small), which makes
    the box bound very conservative. Here ``|w_2,j| <= max(h_Z(c_j), h_Z(-c_j))`` with
    ``c_j = [dA_j, dB_j, dE_j]`` (exact: one LP per model, row and sign).
    """
    A = as_array(A, "A", (None, None))
    n = A.shape[0]
    B = as_array(B, "B", (n, None))
    E = as_array(E, "E", (n, None))
    m, q = B.shape[1], E.shape[1]
    if not isinstance(xuw_set, Polytope) or xuw_set.dim != n + m + q:
        raise ValueError(f"xuw_set must be a Polytope in R^{n + m + q} (z = [x; u; w])")
    models = list(models)
    if not models:
        raise ValueError("models must contain at least one perturbed model")
    L2 = np.zeros(n)
    for k, mdl in enumerate(models):
        Ai, Bi, Ei = _model_triplet(mdl, n, m, q, k)
        Cmat = np.hstack([Ai - A, Bi - B, Ei - E])
        rows = np.abs(Cmat).max(axis=1) > 0
        if not rows.any():
            continue
        h = np.maximum(xuw_set.support(Cmat[rows]), xuw_set.support(-Cmat[rows]))
        if not np.isfinite(h).all():
            raise ValueError("xuw_set is unbounded along a perturbation direction")
        L2[rows] = np.maximum(L2[rows], h)
    return L2
