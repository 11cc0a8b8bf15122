"""Tightened constraints X (-) S and U (-) K S (eq. (constraints)) as affine maps of hw.

Every constraint ``lo <= F x <= hi`` (a Box row or a Polytope row) is kept in the scaled,
row-normalised coordinates the QP uses: ``x = diag(s_x) x^``, the row ``F diag(s_x)``
divided by its norm nu. With the tube S(hw) of mrpi.py (support ``D c_S + M hw``):

    lo' + M' hw  <=  F' x^  <=  hi' - M' hw,
    hi' = (hi - F c_S) / nu - b,    lo' = (lo - F c_S) / nu + b,    M' = M / nu,

for states, and the same with F K for inputs; b is the backoff (covers the solver
tolerance). Unbounded sides stay +-inf. Only ``M' hw`` changes from step to step, so the
LRMPC re-tightening with the learned half-widths is one mat-vec.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lrmpc_ros.tube.mrpi import ParametricMRPI
from lrmpc_ros.tube.sets import Box, Polytope

__all__ = ["Tightening", "constraint_rows"]


def constraint_rows(S, dim: int, name: str):
    """Two-sided rows (F, lo, hi) of a Box / Polytope / None (None: no rows)."""
    if S is None:
        return np.zeros((0, dim)), np.zeros(0), np.zeros(0)
    if isinstance(S, Box):
        if S.dim != dim:
            raise ValueError(f"{name} has dimension {S.dim}, expected {dim}")
        keep = np.isfinite(S.lo) | np.isfinite(S.hi)
        return np.eye(dim)[keep], S.lo[keep].copy(), S.hi[keep].copy()
    if isinstance(S, Polytope):
        if S.dim != dim:
            raise ValueError(f"{name} has dimension {S.dim}, expected {dim}")
        return S.F.copy(), np.full(S.F.shape[0], -np.inf), S.f.copy()
    raise ValueError(f"{name} must be a Box, a Polytope or None, got {type(S).__name__}")


def _polytope(F, lo, hi) -> Polytope:
    """{x : lo <= F x <= hi} with the infinite sides left out."""
    up, dn = np.isfinite(hi), np.isfinite(lo)
    return Polytope(np.vstack([F[up], -F[dn]]), np.concatenate([hi[up], -lo[dn]]))


@dataclass(frozen=True, eq=False)
class Tightening:
    """Scaled, row-normalised constraint rows and their margins (module docstring).

    F_x (r_x, n), F_u (r_u, m): the rows F'. lo_x, hi_x, lo_u, hi_u: the bounds lo', hi'
    at hw = 0 (shifted by F c_S, backed off by b; +-inf where unbounded). M_x, M_u
    (r, q + n): the normalised margin maps M'. margin_map_x, margin_map_u: the same in
    original units, h_S(F_i) - F_i c_S = (M hw)_i (what a step reports). backoff: b.
    """

    F_x: np.ndarray
    F_u: np.ndarray
    lo_x: np.ndarray
    hi_x: np.ndarray
    lo_u: np.ndarray
    hi_u: np.ndarray
    M_x: np.ndarray
    M_u: np.ndarray
    margin_map_x: np.ndarray
    margin_map_u: np.ndarray
    backoff: float

    @classmethod
    def build(cls, rows_x, rows_u, K, sx, su, mrpi: ParametricMRPI | None, n_hw, backoff):
        """From the rows (F, lo, hi) of X and U, the gain K, the scaling and the tube S
        (None: no tube, zero margins); n_hw = q + n is the length of hw."""
        (Fx, lox, hix), (Fu, lou, hiu) = rows_x, rows_u
        rx, ru = Fx.shape[0], Fu.shape[0]
        if mrpi is not None:
            shift_x, Mx = mrpi.support_matrix(Fx)
            shift_u, Mu = mrpi.support_matrix(Fu @ K)
        else:
            shift_x, Mx = np.zeros(rx), np.zeros((rx, n_hw))
            shift_u, Mu = np.zeros(ru), np.zeros((ru, n_hw))
        Fxh, Fuh = Fx * sx[None, :], Fu * su[None, :]
        nux = np.linalg.norm(Fxh, axis=1) if rx else np.zeros(0)
        nuu = np.linalg.norm(Fuh, axis=1) if ru else np.zeros(0)
        if (nux == 0).any() or (nuu == 0).any():
            raise ValueError("constraint rows must be non-zero")
        ix, iu = 1.0 / nux, 1.0 / nuu
        return cls(
            F_x=Fxh / nux[:, None],
            F_u=Fuh / nuu[:, None],
            lo_x=np.where(np.isfinite(lox), (lox - shift_x) * ix + backoff, -np.inf),
            hi_x=np.where(np.isfinite(hix), (hix - shift_x) * ix - backoff, np.inf),
            lo_u=np.where(np.isfinite(lou), (lou - shift_u) * iu + backoff, -np.inf),
            hi_u=np.where(np.isfinite(hiu), (hiu - shift_u) * iu - backoff, np.inf),
            M_x=Mx * ix[:, None],
            M_u=Mu * iu[:, None],
            margin_map_x=Mx,
            margin_map_u=Mu,
            backoff=backoff,
        )

    @property
    def n_rows_x(self) -> int:
        return self.F_x.shape[0]

    @property
    def n_rows_u(self) -> int:
        return self.F_u.shape[0]

    def one_sided_finite(self) -> np.ndarray:
        """Mask of the finite one-sided rows, in the order of :meth:`slack`."""
        return np.concatenate(
            [
                np.isfinite(self.hi_x),
                np.isfinite(self.lo_x),
                np.isfinite(self.hi_u),
                np.isfinite(self.lo_u),
            ]
        )

    def one_sided_rows(self, K_scaled) -> np.ndarray:
        """The finite one-sided rows in (x^, and u^ = K^ x^) space: H of the terminal set."""
        FuK = self.F_u @ K_scaled
        return np.vstack(
            [
                self.F_x[np.isfinite(self.hi_x)],
                -self.F_x[np.isfinite(self.lo_x)],
                FuK[np.isfinite(self.hi_u)],
                -FuK[np.isfinite(self.lo_u)],
            ]
        )

    def slack(self, x_scaled, u_scaled, hw) -> np.ndarray:
        """Distance of (x^, u^) to every one-sided tightened bound at half-widths hw."""
        mx = self.M_x @ hw
        mu = self.M_u @ hw
        Fx = self.F_x @ x_scaled
        Fu = self.F_u @ u_scaled
        return np.concatenate(
            [self.hi_x - mx - Fx, Fx - self.lo_x - mx, self.hi_u - mu - Fu, Fu - self.lo_u - mu]
        )

    def centres(self):
        """Chebyshev centres (x^, u^) of the backed-off sets {lo' <= F' z <= hi'}."""
        return _chebyshev_centre(self.F_x, self.lo_x, self.hi_x), _chebyshev_centre(
            self.F_u, self.lo_u, self.hi_u
        )

    def sets(self, hw, sx, su):
        """(X-bar, U-bar) as Polytopes in original units for the half-widths hw."""
        mx, mu = self.M_x @ hw, self.M_u @ hw
        X = _polytope(self.F_x / sx[None, :], self.lo_x + mx, self.hi_x - mx)
        U = _polytope(self.F_u / su[None, :], self.lo_u + mu, self.hi_u - mu)
        return X, U


def _chebyshev_centre(F, lo, hi):
    if F.shape[0] == 0:
        return np.zeros(F.shape[1])
    try:
        return _polytope(F, lo, hi).chebyshev_centre()[0]
    except ValueError:
        raise ValueError(
            "tightened constraint set is empty: the tube S is larger than X or "
            "U allows (reduce the disturbance set or relax the constraints)"
        ) from None
