"""Outer RPI approximation of the minimal RPI set S_K(inf), linear in the half-widths.

Paper: S_K(k) = (+)_{j<k} A_K^j W (eq. (W)), with W replaced by the learned W-hat in
eq. (hatW); the tube is x in x~ (+) S_K(inf) and the constraints are tightened by it,
eq. (constraints).

Set-up. ``W(hw) = c_W (+) W0(hw)`` with ``W0(hw) = G0 diag(hw) [-1, 1]^p`` (symmetric;
``hw >= 0`` the box half-widths, here ``[w1_halfwidths; L2]``, ``G0 = [E, I]``). The
mRPI set of ``e+ = A_K e + w`` is ``F_inf(W) = c_S (+) F_inf(W0)`` with
``c_S = (I - A_K)^{-1} c_W`` and ``F_k(W0) = (+)_{j<k} A_K^j W0``.

Bound (a norm-based variant of Rakovic et al., 2005, that needs no full-dimensional
W). Fix weights ``v > 0``, the norm ``||x||_v = max_i |x_i| / v_i`` with unit ball
``B_v = diag(v) [-1, 1]^n``, the induced norm ``||M||_v = max_i (|M| v)_i / v_i``, and

* m >= 1 with ``alpha_m = ||A_K^m||_v < 1`` (exists since A_K is Schur; m is chosen
  with alpha_m <= 1/2 when that costs few extra terms),
* ``rho_s(hw) = r_s^T hw``, ``(r_s)_k = max_i |A_K^s G0|_ik / v_i``, so that every
  ``w`` in W0(hw) has ``||A_K^s w||_v <= rho_s(hw)``.

Then, with ``beta(hw) = rho_s(hw) / (1 - alpha_m)``,

    S(hw) = c_S (+) F_s(W0(hw)) (+) beta(hw) F_m(B_v)

is robust positively invariant for every hw >= 0:

    A_K F_s(W0) (+) W0 = F_s(W0) (+) A_K^s W0,          A_K^s W0 in rho_s B_v,
    A_K beta F_m(B_v) in beta (+)_{1<=j<m} A_K^j B_v (+) beta alpha_m B_v,
    rho_s + beta alpha_m = beta.

Hence S_K(inf) = F_inf is contained in S(hw) (A_K Schur: the mRPI set lies in every
closed RPI set), and since F_s(W0) lies in F_inf(W0), S(hw) is within
``eps_i = beta(hw) (sum_{j<m} |A_K^j| v)_i`` of S_K(inf) along every axis (Hausdorff
bound, ``epsilon``). ``alpha`` reported is ``||A_K^s||_v`` (the Rakovic alpha of the
norm ball: A_K^s B_v in alpha B_v); s is the smallest integer with
``||epsilon||_v <= eps_rel ||F_s(W0)||_v`` at the design half-widths.

Why this form. The classical test ``A_K^s W subset alpha W`` fails when W is not
full-dimensional (delay-augmented model: the stored previous input receives no
disturbance). Here alpha_m, r_s depend only on (A_K, G0, s, m, v), not on hw: the bound
holds for *every* hw >= 0 with the same (s, m, v), so LRMPC may change the half-widths
every step; only the tightness depends on how far they are from the design value.

Linearity. For a direction d, ``h_S(d) = d^T c_S + sum_{j<s} |d^T A_K^j G0| hw
+ (sum_{j<m} |d^T A_K^j| v) r_s^T hw / (1 - alpha_m)``: linear in hw. The margins of
all constraint rows D are ``D c_S + M hw`` with M precomputed (:meth:`support_matrix`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lrmpc_ros.tube.lqr import check_schur
from lrmpc_ros.tube.sets import Zonotope, as_array

__all__ = ["MRPIReport", "ParametricMRPI"]


def _vnorm(M, v):
    """Induced weighted-inf norm ||M||_v = max_i (|M| v)_i / v_i."""
    return float(np.max((np.abs(M) @ v) / v))


def _default_weights(A_K, G0, hw_ref, sigma, floor_rel):
    """v: the interval hull of F_n(W0(hw_ref)), floored at floor_rel of its largest entry
    (in units of sigma) so that directions without disturbance keep a positive weight."""
    n = A_K.shape[0]
    acc, M = np.zeros(n), np.eye(n)
    for _ in range(n):
        acc += np.abs(M @ G0) @ hw_ref
        M = A_K @ M
    vmax = np.max(acc / sigma) if n else 0.0
    return np.maximum(acc, floor_rel * (vmax if vmax > 0 else 1.0) * sigma)


def _tail_order(powers, A_K, v, s_max, tail_alpha):
    """(m, alpha_m): the smallest m with ||A_K^m||_v <= tail_alpha, searched up to four
    times the first m with alpha_m < 1 (else that first m). Appends A_K^k to ``powers``."""
    first = None
    for k in range(1, s_max + 1):
        powers.append(A_K @ powers[-1])
        am = _vnorm(powers[-1], v)
        if am < 1.0 and first is None:
            first = (k, am)
        if am <= tail_alpha:
            return k, am
        if first is not None and k >= 4 * first[0]:
            break
    if first is None:
        raise ValueError(f"||A_K^m||_v >= 1 for all m <= s_max={s_max}")
    return first


def _exact_order(powers, A_K, G0, hw_ref, v, alpha_m, tail_sum, s_max, eps_rel, s):
    """(s, r_s, beta, epsilon, epsilon_rel) at the given s, or at the smallest s with
    epsilon_rel <= eps_rel. Extends ``powers`` as far as needed."""
    n, p = G0.shape
    sum_abs_G = np.zeros((n, p))
    for k in range(1, s_max + 1):
        while len(powers) <= k:
            powers.append(A_K @ powers[-1])
        sum_abs_G += np.abs(powers[k - 1] @ G0)
        r_s = (np.abs(powers[k] @ G0) / v[:, None]).max(axis=0)
        beta = float(r_s @ hw_ref) / (1.0 - alpha_m)
        eps = beta * tail_sum
        size = float(np.max((sum_abs_G @ hw_ref) / v))
        eps_rel_k = float(np.max(eps / v)) / size if size > 0 else 0.0
        if (s is not None and k == s) or (s is None and eps_rel_k <= eps_rel):
            return k, r_s, beta, eps, eps_rel_k
    raise ValueError(f"no s <= s_max={s_max} reaches epsilon_rel <= {eps_rel}")


@dataclass(frozen=True)
class MRPIReport:
    """Design summary at the design half-widths.

    s: number of exact terms; alpha = ||A_K^s||_v; m, alpha_m: tail order and its
    contraction; beta: tail scale; epsilon (n,): per-axis bound on the excess of S over
    S_K(inf); epsilon_rel = ||epsilon||_v / ||F_s(W0)||_v; n_generators of S.
    """

    s: int
    alpha: float
    m: int
    alpha_m: float
    weights: np.ndarray
    beta: float
    epsilon: np.ndarray
    epsilon_rel: float
    n_generators: int


class ParametricMRPI:
    """S(hw): RPI outer approximation of S_K(inf) for W(hw), valid for every hw >= 0.

    Parameters
    ----------
    A_K : (n, n) Schur matrix A + B K (eq. (Ak)).
    G0 : (n, p) generator directions per unit half-width (``BoxDisturbance.directions``).
    hw_ref : (p,) design half-widths; used to choose v and s only.
    centre : (n,) centre c_W of W (default 0).
    weights : (n,) v > 0 of the norm; default: the interval hull of F_n(W0(hw_ref)),
        floored at ``floor_rel`` times its largest entry (in ``state_scale`` units).
    eps_rel : s is the smallest integer with epsilon_rel <= eps_rel (or ``s`` if given).
    tail_alpha : m is the smallest integer with alpha_m <= tail_alpha (if one exists
        below 4 times the first m with alpha_m < 1; else that first m).
    """

    def __init__(
        self,
        A_K,
        G0,
        hw_ref,
        centre=None,
        weights=None,
        eps_rel: float = 1e-3,
        s_max: int = 500,
        s: int | None = None,
        state_scale=None,
        floor_rel: float = 1e-3,
        tail_alpha: float = 0.5,
    ):
        A_K = as_array(A_K, "A_K", (None, None))
        n = A_K.shape[0]
        if A_K.shape != (n, n):
            raise ValueError(f"A_K must be square, got {A_K.shape}")
        check_schur(A_K)
        G0 = as_array(G0, "G0", (n, None))
        p = G0.shape[1]
        hw_ref = as_array(hw_ref, "hw_ref", (p,))
        if (hw_ref < 0).any():
            raise ValueError("hw_ref must be >= 0")
        c_W = np.zeros(n) if centre is None else as_array(centre, "centre", (n,))
        if not (0 < eps_rel < 1):
            raise ValueError(f"eps_rel must be in (0, 1), got {eps_rel}")
        if s is not None and (int(s) != s or s < 1):
            raise ValueError(f"s must be an integer >= 1, got {s}")
        sigma = np.ones(n) if state_scale is None else as_array(state_scale, "state_scale", (n,))
        if (sigma <= 0).any():
            raise ValueError("state_scale must be > 0")
        self.A_K, self.G0, self.n, self.p = A_K, G0, n, p
        self.hw_ref, self.c_W = hw_ref, c_W
        self.c_S = np.linalg.solve(np.eye(n) - A_K, c_W)
        if weights is None:
            v = _default_weights(A_K, G0, hw_ref, sigma, floor_rel)
        else:
            v = as_array(weights, "weights", (n,))
            if (v <= 0).any():
                raise ValueError("weights must be > 0")
        self.v = v
        powers = [np.eye(n)]  # A_K^j, extended by the two order searches
        self.m_tail, self.alpha_m = _tail_order(powers, A_K, v, s_max, tail_alpha)
        self._tail_sum = sum(np.abs(powers[j]) for j in range(self.m_tail)) @ v
        k, r_s, beta, eps, eps_rel_k = _exact_order(
            powers, A_K, G0, hw_ref, v, self.alpha_m, self._tail_sum, s_max, eps_rel, s
        )
        self.s = k
        self.r_s = r_s
        self.coef = 1.0 / (1.0 - self.alpha_m)
        self.alpha = _vnorm(powers[k], v)
        self.powers = np.array(powers[: max(k, self.m_tail)])  # A_K^j, j < max(s, m)
        self.report = MRPIReport(
            s=k,
            alpha=self.alpha,
            m=self.m_tail,
            alpha_m=self.alpha_m,
            weights=v.copy(),
            beta=beta,
            epsilon=eps.copy(),
            epsilon_rel=eps_rel_k,
            n_generators=k * p + self.m_tail * n,
        )

    # ------------------------------------------------------------------ queries
    def beta(self, hw) -> float:
        """beta(hw) = r_s^T hw / (1 - alpha_m), the scale of the tail term."""
        return self.coef * float(self.r_s @ np.asarray(hw, dtype=float))

    def support_matrix(self, D):
        """(shift, M): h_S(D_i) = shift_i + (M @ hw)_i for every hw >= 0; exact for S(hw).

        Also ``h_S(-D_i) = -shift_i + (M @ hw)_i`` (S is symmetric about c_S).
        """
        D = np.atleast_2d(np.asarray(D, dtype=float))
        if D.shape[1] != self.n:
            raise ValueError(f"D must have {self.n} columns, got {D.shape}")
        DA = np.einsum("kn,jnm->jkm", D, self.powers)  # D A^j
        M = np.abs(DA[: self.s] @ self.G0).sum(axis=0)  # sum_{j<s} |D A^j G0|
        tail = (np.abs(DA[: self.m_tail]) @ self.v).sum(axis=0)  # sum_{j<m} |D A^j| v
        return D @ self.c_S, M + self.coef * np.outer(tail, self.r_s)

    def generators(self, which):
        """(G, L): the set is ``c_S + {G mu : |mu| <= L hw}`` (L >= 0, linear in hw).

        ``which='full'``: S(hw) itself (RPI). ``which=k`` (int, 0 <= k <= s): the inner
        set c_S (+) F_k(W0(hw)), contained in S_K(inf) (0 is in W0).
        """
        n, p = self.n, self.p
        if which == "full":
            Gw = np.hstack([self.powers[j] @ self.G0 for j in range(self.s)])
            Gv = np.hstack([self.powers[j] for j in range(self.m_tail)])
            Lw = np.tile(np.eye(p), (self.s, 1))
            Lv = self.coef * np.outer(np.tile(self.v, self.m_tail), self.r_s)
            return np.hstack([Gw, Gv]), np.vstack([Lw, Lv])
        if isinstance(which, str) or int(which) != which or not (0 <= which <= self.s):
            raise ValueError(
                f"which must be 'full' or an integer in [0, s={self.s}], got {which!r}"
            )
        k = int(which)
        if k == 0:
            return np.zeros((n, 0)), np.zeros((0, p))
        G = np.hstack([self.powers[j] @ self.G0 for j in range(k)])
        return G, np.tile(np.eye(p), (k, 1))

    def zonotope(self, hw) -> Zonotope:
        """S(hw) with all its generators (s p + m n of them)."""
        G, L = self.generators("full")
        return Zonotope(self.c_S, G * (L @ self._hw(hw))[None, :])

    def inner_zonotope(self, hw, order: int) -> Zonotope:
        """c_S (+) F_order(W0(hw)), a subset of S_K(inf)."""
        G, L = self.generators(order)
        return Zonotope(self.c_S, G * (L @ self._hw(hw))[None, :])

    def epsilon(self, hw) -> np.ndarray:
        """Per-axis bound on the excess of S(hw) over S_K(inf)."""
        return self.beta(self._hw(hw)) * self._tail_sum

    def interval_hull_matrix(self):
        """(centre, M): the interval hull of S(hw) is c_S +- M @ hw."""
        return self.support_matrix(np.eye(self.n))

    def _hw(self, hw):
        hw = as_array(hw, "hw", (self.p,))
        if (hw < 0).any():
            raise ValueError("half-widths must be >= 0")
        return hw
