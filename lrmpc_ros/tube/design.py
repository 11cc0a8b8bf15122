"""The tube design: everything of eq. (OptimFinal) that is fixed before the first step.

Built once from (model, constraints, disturbance, N, Q, R, options), frozen, and free of
any solver: the scaling x = diag(s_x) x^, u = diag(s_u) u^; the ancillary gain K and
terminal weight P (lqr.py, eq. (FeedPol), (Ak)); the tube S(hw), a parametric RPI outer
approximation of S_K(inf) (mrpi.py, eq. (W), (hatW)); the tightening maps of X (-) S and
U (-) K S (tightening.py, eq. (constraints)); the initial set Omega_0 of
``x_t - x~_0``; the terminal set X_f = theta O (terminal.py, Lemma 1) and the
steady-state maps (x_r, u_r) = G (r, w_bar). Its numbers (rho(A_K), mrpi.report's s,
alpha, epsilon, the margins) are the ones docs/tube.md quotes.

Omega_0, by ``options.initial_constraint`` (docs/tube.md section 5):

* ``'inner'`` (default): ``c_S (+) F_k(W(hw))`` with k = ``initial_set_order``, a
  zonotope contained in S_K(inf): ``x_t - x~_0 - c_S = G mu``, ``|mu| <= L hw``.
* ``'rpi'``: the whole zonotope S(hw), its tail enlarged by gamma to absorb solver
  round-off; S is RPI, so the shifted plan of Theorem 1 stays feasible for the QP.
* ``'measured'``: ``x~_0 = x_t`` (the paper's Algorithm 1 step 4); no generators.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from lrmpc_ros.tube.disturbance import BoxDisturbance
from lrmpc_ros.tube.lqr import check_schur, lqr, lyapunov_terminal_weight, spectral_radius
from lrmpc_ros.tube.mrpi import ParametricMRPI
from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.sets import Box, Polytope, as_array
from lrmpc_ros.tube.terminal import ScaledTerminalSet, steady_state_operator
from lrmpc_ros.tube.tightening import Tightening, constraint_rows

__all__ = ["Constraints", "InitialSet", "LTIModel", "ScaledModel", "TubeDesign"]


@dataclass(frozen=True)
class LTIModel:
    """x+ = A x + B u + E w, y = C x (discrete time)."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray


@dataclass(frozen=True)
class Constraints:
    """State set X and input set U (``Box`` or ``Polytope``; ``None`` = unconstrained)."""

    x: Box | Polytope | None = None
    u: Box | Polytope | None = None


class ScaledModel(NamedTuple):
    """A^, B^, E^, K^ of the scaled coordinates x = diag(s_x) x^, u = diag(s_u) u^."""

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    K: np.ndarray


@dataclass(frozen=True, eq=False)
class InitialSet:
    """Omega_0 = c_S (+) {G mu : |mu| <= L hw + offset}, original units (module docstring).

    mode: 'inner' | 'rpi' | 'measured' (then G has no columns: x~_0 = x_t). Generators
    that are zero or whose bound cannot become positive are left out. gamma: the
    enlargement of the tail of S in 'rpi' mode (0 otherwise).
    """

    mode: str
    G: np.ndarray
    L: np.ndarray
    offset: np.ndarray
    gamma: float


@dataclass(frozen=True, eq=False)
class TubeDesign:
    """The frozen design of a tube MPC (module docstring); see :meth:`build`.

    A, B, E, C: the model; N, Q, R: horizon and stage weights; sx, su: the scaling;
    K, P, A_K = A + B K; scaled: the model and K in scaled coordinates. tube: False for
    the nominal MPC (S = {0}). mrpi: the tube S(hw) (None without a tube); hw_ref: the
    design half-widths [w1_halfwidths; L2]; c_S: centre of S; hull_centre, hull_map:
    the interval hull of S(hw) is hull_centre +- hull_map @ hw. tightening: the rows of
    X (-) S, U (-) K S; initial_set: Omega_0; Gxr, Gxw, Gur, Guw: the steady-state maps;
    terminal_mode: 'polytope' | 'equality' | 'none'; terminal: X_f = theta O (None
    unless 'polytope'); terminal_rows: which one-sided tightened rows form O's H.
    """

    A: np.ndarray
    B: np.ndarray
    E: np.ndarray
    C: np.ndarray
    N: int
    Q: np.ndarray
    R: np.ndarray
    constraints: Constraints
    disturbance: BoxDisturbance | None
    sx: np.ndarray
    su: np.ndarray
    K: np.ndarray
    P: np.ndarray
    A_K: np.ndarray
    scaled: ScaledModel
    tube: bool
    mrpi: ParametricMRPI | None
    hw_ref: np.ndarray
    c_S: np.ndarray
    hull_centre: np.ndarray
    hull_map: np.ndarray
    tightening: Tightening
    initial_set: InitialSet
    Gxr: np.ndarray
    Gxw: np.ndarray
    Gur: np.ndarray
    Guw: np.ndarray
    terminal_mode: str
    terminal: ScaledTerminalSet | None
    terminal_rows: np.ndarray

    def __post_init__(self) -> None:
        for f in fields(self):  # read-only arrays: nothing downstream may change the design
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @classmethod
    def build(
        cls,
        model,
        constraints: Constraints | None,
        disturbance: BoxDisturbance | None,
        N: int,
        Q,
        R,
        options: TubeMPCOptions,
    ) -> TubeDesign:
        """Validate the problem and compute the design (ValueError naming the argument)."""
        A, B, E, C = _model_matrices(model)
        n, m, q = A.shape[0], B.shape[1], E.shape[1]
        Q, R, constraints = _check_problem(n, m, q, constraints, disturbance, N, Q, R)
        sx, su = _scaling(constraints, B, options)
        K, P, A_K = _gains(A, B, Q, R, sx, su, options)
        rows_x = constraint_rows(constraints.x, n, "constraints.x")
        rows_u = constraint_rows(constraints.u, m, "constraints.u")
        tube = options.tube and disturbance is not None
        mode = options.initial_constraint if tube else "measured"
        mrpi = _tube(disturbance, E, A_K, sx, mode, options) if tube else None
        if mrpi is not None:
            hw_ref, c_S = mrpi.hw_ref.copy(), mrpi.c_S.copy()
            hull_centre, hull_map = mrpi.interval_hull_matrix()
        else:
            hw_ref, c_S = np.zeros(q + n), np.zeros(n)
            hull_centre, hull_map = np.zeros(n), np.zeros((n, q + n))
        tightening = Tightening.build(rows_x, rows_u, K, sx, su, mrpi, q + n, options.backoff_value)
        Gxr, Gxw, Gur, Guw = steady_state_operator(A, B, E, C)
        scaled = ScaledModel(
            A * sx[None, :] / sx[:, None],
            B * su[None, :] / sx[:, None],
            E / sx[:, None],
            K * sx[None, :] / su[:, None],
        )
        initial_set = _initial_set(mode, mrpi, tightening, K, sx, su, hw_ref, q, options)
        terminal, terminal_rows = None, np.zeros(0, dtype=bool)
        if options.terminal == "polytope":
            maps = (Gxr, Gxw, Gur, Guw)
            terminal, terminal_rows = _terminal_set(
                scaled, tightening, maps, sx, su, hw_ref, C.shape[0], q, options
            )
        return cls(
            A=A,
            B=B,
            E=E,
            C=C,
            N=int(N),
            Q=Q,
            R=R,
            constraints=constraints,
            disturbance=disturbance,
            sx=sx,
            su=su,
            K=K,
            P=P,
            A_K=A_K,
            scaled=scaled,
            tube=tube,
            mrpi=mrpi,
            hw_ref=hw_ref,
            c_S=c_S,
            hull_centre=hull_centre,
            hull_map=hull_map,
            tightening=tightening,
            initial_set=initial_set,
            Gxr=Gxr,
            Gxw=Gxw,
            Gur=Gur,
            Guw=Guw,
            terminal_mode=options.terminal,
            terminal=terminal,
            terminal_rows=terminal_rows,
        )

    # ------------------------------------------------------------------ dimensions
    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def q(self) -> int:
        return self.E.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]

    # ------------------------------------------------------------------ quantities
    @property
    def spectral_radius(self) -> float:
        """rho(A_K) of the error dynamics e+ = A_K e + w (< 1)."""
        return spectral_radius(self.A_K)

    def halfwidths(self, w1_halfwidths=None, w2_halfwidths=None) -> np.ndarray:
        """hw = [w1_halfwidths; L2] (the design value of each part given as None)."""
        hw = self.hw_ref.copy()
        if w1_halfwidths is not None:
            hw[: self.q] = as_array(w1_halfwidths, "w1_halfwidths", (self.q,))
        if w2_halfwidths is not None:
            hw[self.q :] = as_array(w2_halfwidths, "w2_halfwidths", hw[self.q :].shape)
        return hw

    def margins(self, w1_halfwidths=None, w2_halfwidths=None):
        """(margins_x, margins_u): h_S(F_i) - F_i c_S of every state / input row (and with
        F K for the inputs), original units, for the given (or the design) half-widths."""
        hw = self.halfwidths(w1_halfwidths, w2_halfwidths)
        return self.tightening.margin_map_x @ hw, self.tightening.margin_map_u @ hw

    def tightened_sets(self, w1_halfwidths=None, w2_halfwidths=None):
        """(X-bar, U-bar) as Polytopes in original units for the given half-widths."""
        hw = self.halfwidths(w1_halfwidths, w2_halfwidths)
        return self.tightening.sets(hw, self.sx, self.su)

    def steady_state(self, r, w_bar=None):
        """(x_r, u_r) with x_r = A x_r + B u_r + E w_bar, C x_r = r (Lemma 1)."""
        r = as_array(r, "r", (self.p,))
        w = np.zeros(self.q) if w_bar is None else as_array(w_bar, "w_bar", (self.q,))
        return self.Gxr @ r + self.Gxw @ w, self.Gur @ r + self.Guw @ w

    def terminal_slack(self, x_scaled, u_scaled, hw) -> np.ndarray:
        """b(t): distances of the steady state (x^_r, u^_r) to the tightened bounds that
        shape O; X_f = theta O with theta = min_i b_i / h_O(H_i) (terminal.py)."""
        return self.tightening.slack(x_scaled, u_scaled, hw)[self.terminal_rows]


def _model_matrices(model):
    """(A, B, E, C) of an object or a dict with these entries (E optional, C required)."""
    if isinstance(model, dict):
        get = model.get
    else:

        def get(k, default=None):
            return getattr(model, k, default)

    A = as_array(get("A"), "model.A", (None, None))
    n = A.shape[0]
    if A.shape != (n, n):
        raise ValueError(f"model.A must be square, got {A.shape}")
    B = as_array(get("B"), "model.B", (n, None))
    Eraw = get("E")
    E = np.zeros((n, 1)) if Eraw is None else as_array(Eraw, "model.E", (n, None))
    Craw = get("C")
    if Craw is None:
        raise ValueError("model.C is required (the reference r is tracked as C x = r)")
    C = as_array(Craw, "model.C", (None, n))
    return A, B, E, C


def _check_problem(n, m, q, constraints, disturbance, N, Q, R):
    """(Q, R, constraints) validated for n states, m inputs, q disturbance inputs."""
    if not isinstance(N, (int, np.integer)) or isinstance(N, bool) or N < 1:
        raise ValueError(f"N must be an integer >= 1, got {N!r}")
    if Q is None or R is None:
        raise ValueError("Q and R are required")
    Q = as_array(Q, "Q", (n, n))
    R = as_array(R, "R", (m, m))
    constraints = constraints if constraints is not None else Constraints()
    if not isinstance(constraints, Constraints):
        raise ValueError("constraints must be a Constraints(x=..., u=...)")
    if disturbance is not None and not isinstance(disturbance, BoxDisturbance):
        raise ValueError("disturbance must be a BoxDisturbance or None")
    if disturbance is not None and disturbance.q != q:
        raise ValueError(f"disturbance.w1_halfwidths must have {q} entries (E has {q} columns)")
    return Q, R, constraints


def _hull_scale(S, dim, unbounded=1.0):
    """Half-widths of the interval hull (``unbounded`` where unbounded, 1 if degenerate)."""
    if S is None:
        return np.full(dim, unbounded)
    if isinstance(S, Box):
        lo, hi = S.lo, S.hi
    else:
        eye = np.eye(dim)
        hi, lo = S.support(eye), -S.support(-eye)
    with np.errstate(invalid="ignore"):
        h = 0.5 * (hi - lo)
    ok = np.isfinite(h) & (h > 0)
    out = np.where(np.isfinite(h), 1.0, unbounded)
    out[ok] = h[ok]
    return out


def _scaling(constraints: Constraints, B, o: TubeMPCOptions):
    """(s_x, s_u): given, or the constraint hulls' half-widths; an unbounded state gets
    the one-step effect of the largest input, (|B| s_u)_i."""
    n, m = B.shape
    su = (
        _hull_scale(constraints.u, m)
        if o.input_scale is None
        else as_array(o.input_scale, "options.input_scale", (m,))
    )
    if o.state_scale is None:
        sx = _hull_scale(constraints.x, n)
        free = _hull_scale(constraints.x, n, unbounded=np.nan)
        step_size = np.abs(B) @ su
        pick = np.isnan(free) & (step_size > 0)
        sx[pick] = step_size[pick]
    else:
        sx = as_array(o.state_scale, "options.state_scale", (n,))
    if (sx <= 0).any() or (su <= 0).any():
        raise ValueError("options.state_scale / input_scale must be > 0")
    return sx, su


def _gains(A, B, Q, R, sx, su, o: TubeMPCOptions):
    """(K, P, A_K): K = LQR(Q_K, R_K) unless given; P = DARE solution when K = LQR(Q, R),
    else the Lyapunov solution of P = Q + K^T R K + A_K^T P A_K (unless given)."""
    n, m = B.shape
    if o.K is None:
        QK = Q if o.Q_K is None else as_array(o.Q_K, "options.Q_K", (n, n))
        RK = R if o.R_K is None else as_array(o.R_K, "options.R_K", (m, m))
        res = lqr(A, B, QK, RK, sx, su)
        K = res.K
        P = res.P if o.Q_K is None and o.R_K is None else None
    else:
        K = as_array(o.K, "options.K", (m, n))
        P = None
    A_K = A + B @ K
    check_schur(A_K)
    if o.P is not None:
        P = as_array(o.P, "options.P", (n, n))
    elif P is None:
        P = lyapunov_terminal_weight(A, B, K, Q, R)
    return K, P, A_K


def _tube(disturbance: BoxDisturbance, E, A_K, sx, mode, o: TubeMPCOptions) -> ParametricMRPI:
    """S(hw) for W = E W_1 (+) W_2 (mrpi.py); 'measured' needs a centred W (x~_0 = x_t
    leaves no room for the offset c_S)."""
    G0, hw_ref, c_W = disturbance.directions(E)
    mrpi = ParametricMRPI(
        A_K,
        G0,
        hw_ref,
        c_W,
        weights=o.mrpi_weights,
        eps_rel=o.mrpi_eps_rel,
        s=o.mrpi_s,
        state_scale=sx,
    )
    if mode == "measured" and np.any(c_W != 0):
        raise ValueError(
            "initial_constraint='measured' needs a centred W (w1_centre = 0): "
            "put the centre into the feed-forward w_mean_seq"
        )
    return mrpi


def _initial_set(mode, mrpi, tightening: Tightening, K, sx, su, hw_ref, q, o) -> InitialSet:
    """Omega_0 (module docstring). In 'rpi' mode the tail bound grows by gamma v:
    S (+) gamma F_m(B_v) is still RPI (same proof as S) and absorbs solver round-off of
    up to gamma (1 - alpha_m) in the v-norm per step, so that the shifted plan stays
    feasible at the constraint boundary; its effect on the constraints,
    gamma sum_j |d A_K^j| v, is at most half the backoff."""
    n = sx.shape[0]
    if mode == "measured":
        return InitialSet(mode, np.zeros((n, 0)), np.zeros((0, q + n)), np.zeros(0), 0.0)
    G, L = mrpi.generators("full" if mode == "rpi" else o.initial_set_order)
    offset = np.zeros(G.shape[1])
    gamma = 0.0
    backoff = tightening.backoff
    if mode == "rpi" and backoff > 0:
        D = np.vstack([tightening.F_x / sx[None, :], (tightening.F_u / su[None, :]) @ K])
        tail = sum(np.abs(D @ mrpi.powers[j]) for j in range(mrpi.m_tail)) @ mrpi.v
        gamma = 0.5 * backoff / max(float(tail.max()), 1e-300) if tail.size else 0.0
        offset[-mrpi.m_tail * n :] = gamma * np.tile(mrpi.v, mrpi.m_tail)
    varying = np.zeros(q + n, dtype=bool)
    varying[:q] = True  # the w1 half-widths may change every step
    varying[q:] = hw_ref[q:] > 0  # L2 may be learned below the design where it is > 0
    keep = (np.abs(G).max(axis=0) > 0) & (((L[:, varying] > 0).any(axis=1)) | (offset > 0))
    return InitialSet(mode, G[:, keep], L[keep], offset[keep], gamma)


def _terminal_set(scaled: ScaledModel, tightening: Tightening, maps, sx, su, hw_ref, p, q, o):
    """(O, rows): the maximal invariant set of xi+ = A_K xi inside the tightened rows seen
    from a design point (terminal.py), and which one-sided rows these are."""
    rows = tightening.one_sided_finite()
    H = tightening.one_sided_rows(scaled.K)
    if H.shape[0] == 0:
        raise ValueError("terminal='polytope' needs constraints; use terminal='none'")
    if o.terminal_design_point is not None:
        Gxr, Gxw, Gur, Guw = maps
        r0, w0 = o.terminal_design_point
        r0 = as_array(r0, "terminal_design_point[0]", (p,))
        w0 = as_array(w0, "terminal_design_point[1]", (q,))
        xc = (Gxr @ r0 + Gxw @ w0) / sx
        uc = (Gur @ r0 + Guw @ w0) / su
    else:
        xc, uc = tightening.centres()
    b_ref = tightening.slack(xc, uc, hw_ref)[rows]
    if (b_ref <= 0).any():
        raise ValueError(
            "terminal set: the design point violates the tightened constraints (tube too "
            "large for X, U or bad terminal_design_point)"
        )
    A_K_scaled = scaled.A + scaled.B @ scaled.K
    return ScaledTerminalSet(A_K_scaled, H, b_ref, k_max=o.terminal_k_max), rows
