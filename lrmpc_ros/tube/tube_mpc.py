"""Tube-based robust MPC (eq. (Optim), (OptimFinal), Algorithm 1) as a sparse OSQP QP.

Nominal problem solved every step (scaled coordinates inside, see docs/tube.md):

    min  sum_{k<N} ||x~_k - x_r,k||_Q^2 + ||u~_k - u_r,k||_R^2 + ||x~_N - x_r,N||_P^2
    s.t. x~_{k+1} = A x~_k + B u~_k + E w_bar_k                (nominal model + feed-forward)
         x~_k in X (-) S,  u~_k in U (-) K S                   (eq. (constraints))
         x~_N - x_r,N in X_f                                   (Lemma 1, terminal.py)
         x_t - x~_0 in Omega_0                                 (Mayne et al. 2005)

and the applied input is ``u = u~*_0 + K (x_t - x~*_0)`` (eq. (FeedPol)). S = S(hw) is the
RPI outer approximation of S_K(inf) of mrpi.py; its margins are ``M @ hw`` (one mat-vec
per step, hw = [w1_halfwidths; L2], eq. (distsethat) / (hatW)). Omega_0 (the initial
constraint) is, by ``options.initial_constraint``:

* ``'inner'`` (default): ``c_S (+) F_k(W(hw))`` with k = ``initial_set_order``, a
  zonotope contained in S_K(inf), imposed exactly with k p auxiliary variables
  (``x_t - x~_0 - c_S = sum_j A_K^j G0 mu_j``, ``|mu_j| <= hw``).
* ``'rpi'``: the whole zonotope S(hw) (exact, s p + m n auxiliary variables, its tail
  enlarged by gamma to absorb solver round-off); S is RPI, so the shifted plan of
  Theorem 1 is feasible for the QP itself (fixed r, w_bar and half-widths).
* ``'measured'``: ``x~_0 = x_t`` (the paper's Algorithm 1 step 4).

The reference r enters through the steady state (x_r,k, u_r,k) of the model with the
disturbance mean w_bar_k (offset-free cost, README item 2; ``cost='paper'`` uses the
literal ``||u~_k||_R^2``). A failed solve falls back to the Theorem 1 candidate (eq.
(nextsol)), else to the saturated terminal/ancillary law; see :meth:`TubeMPC.step`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import Enum

import numpy as np
import osqp
import scipy.sparse as sp

from lrmpc_ros.tube.disturbance import BoxDisturbance
from lrmpc_ros.tube.lqr import check_schur, lqr, lyapunov_terminal_weight
from lrmpc_ros.tube.mrpi import ParametricMRPI
from lrmpc_ros.tube.sets import Box, Polytope, as_array
from lrmpc_ros.tube.terminal import ScaledTerminalSet, steady_state_operator

__all__ = ["Constraints", "LTIModel", "StepResult", "StepStatus", "TubeMPC", "TubeMPCOptions"]

_INF = float(osqp.constant("OSQP_INFTY"))
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_NEAR_SOLVED = (
    _SOLVED_INACCURATE,
    int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
    int(osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED),
)
_STATUS_NAMES = {int(v): k for k, v in osqp.SolverStatus.__members__.items()}
_FORCEABLE = ("infeasible", "max_iter", "non_finite", "no_candidate")


class StepStatus(str, Enum):
    """Which input was applied: the QP optimum, the Theorem 1 candidate, the ancillary law."""

    OPTIMAL = "optimal"
    CANDIDATE = "candidate"
    ANCILLARY = "ancillary"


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


@dataclass(frozen=True)
class TubeMPCOptions:
    """Options of :class:`TubeMPC` (all have working defaults).

    tube: False gives the plain nominal MPC (S = {0}, no tightening, x~_0 = x_t).
    K: ancillary gain (m, n) with u = u~ + K (x - x~); default LQR of (Q_K, R_K).
    Q_K, R_K: weights of the ancillary LQR (default: the MPC's Q, R).
    P: terminal weight; default the DARE solution (K = LQR(Q, R)), else the Lyapunov
        solution P = Q + K^T R K + A_K^T P A_K for the given K.
    initial_constraint: 'inner' | 'rpi' | 'measured' (module docstring).
    initial_set_order: k of the inner set c_S (+) F_k(W), 1 <= k <= s.
    terminal: 'polytope' (X_f = theta O, terminal.py) | 'equality' (x~_N = x_r) | 'none'.
    terminal_design_point: (r, w_bar) used to shape O (default: Chebyshev centres).
    cost: 'offset_free' (u~ - u_r) | 'paper' (literal ||u~||_R).
    state_scale, input_scale: positive vectors for the internal scaling (default: the
        half-widths of the constraint sets' interval hulls; for an unbounded state the
        one-step effect of the largest input (|B| s_u)_i, else 1).
    mrpi_eps_rel, mrpi_s, mrpi_weights: passed to ParametricMRPI.
    backoff: extra tightening of every scaled, normalised constraint row (default
        50 max(eps_abs, eps_rel)): it covers the solver tolerance (so the true constraints
        hold without tolerance) and, in 'rpi' mode, the slack gamma of the initial set.
    eps_abs, eps_rel, max_iter, check_termination, adaptive_rho_interval, rho: OSQP
        settings; max_iter_cold applies to the first solve and the first one after an
        ancillary fallback (no usable warm start); time_limit [s] > 0 caps the solve time
        (0: no cap). A solve that stops on either limit triggers the fallback unless its
        primal residual is small (accept_inaccurate).
    accept_inaccurate: treat every OSQP 'solved inaccurate' as a success. By default a
        solve that stopped at max_iter / 'inaccurate' is still used if its primal
        residual is below backoff / 4 (feasible up to what the backoff covers; the plan
        may be slightly suboptimal, which neither safety nor Theorem 1 needs).
    candidate_tol: relative slack (plus the backoff) of the tube check of the Theorem 1
        candidate.
    fast_api: call OSQP's compiled solver object directly (skips ~20 us of Python
        wrapper per step); falls back to the public API if unavailable.
    terminal_k_max: iteration cap of the maximal-invariant-set computation.
    eps_infeasible: OSQP's eps_prim_inf / eps_dual_inf. Smaller than OSQP's 1e-4 default:
        with 1e-4, nearly active QPs at a constraint boundary were declared infeasible;
        a truly infeasible QP is then stopped by max_iter instead.
    aux_regularisation: weight of ||mu^||^2 on the (scaled) auxiliary variables of the
        initial constraint (tie-breaker: makes the QP strictly convex in them; ADMM
        stalls without it).
    """

    tube: bool = True
    K: np.ndarray | None = None
    Q_K: np.ndarray | None = None
    R_K: np.ndarray | None = None
    P: np.ndarray | None = None
    initial_constraint: str = "inner"
    initial_set_order: int = 1
    terminal: str = "polytope"
    terminal_design_point: tuple | None = None
    cost: str = "offset_free"
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    mrpi_eps_rel: float = 1e-3
    mrpi_s: int | None = None
    mrpi_weights: np.ndarray | None = None
    backoff: float | None = None
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 4000
    max_iter_cold: int = 20000
    time_limit: float = 0.0
    check_termination: int = 5
    adaptive_rho_interval: int = 25
    rho: float = 0.1
    accept_inaccurate: bool = False
    candidate_tol: float = 1e-6
    fast_api: bool = True
    terminal_k_max: int = 200
    aux_regularisation: float = 1e-4
    eps_infeasible: float = 1e-6


@dataclass(frozen=True)
class StepResult:
    """Outcome of one :meth:`TubeMPC.step`.

    u: applied input (always finite). x_nom_0, u_nom_0: x~_0, u~_0 of the plan used.
    status: 'optimal' | 'candidate' | 'ancillary'. solver_status: OSQP's status name
    (or 'forced:<kind>'). solve_time_us: OSQP solve time; step_time_us: whole step.
    iterations: ADMM iterations. margins_x, margins_u: tightening h_S(F_i), h_S(K^T G_i)
    of every state / input constraint row (original units; rows are further shifted by
    F c_S for a non-centred W). objective: the cost of eq. (OptimFinal) (nan on
    fallback). theta_f: terminal set scaling. fallback_count: cumulative fallbacks.
    """

    u: np.ndarray
    x_nom_0: np.ndarray
    u_nom_0: np.ndarray
    status: StepStatus
    solver_status: str
    solve_time_us: float
    step_time_us: float
    iterations: int
    margins_x: np.ndarray
    margins_u: np.ndarray
    objective: float
    theta_f: float
    fallback_count: int


def _model_matrices(model):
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


def _rows(S, dim, name):
    """Two-sided rows (F, lo, hi) of a Box / Polytope / None."""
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


class TubeMPC:
    """Tube-based robust MPC (RMPC / LRMPC) and, with ``tube=False``, plain nominal MPC.

    Parameters
    ----------
    model : object (or dict) with A (n,n), B (n,m), E (n,q), C (p,n): x+ = A x + B u + E w.
    constraints : :class:`Constraints` (Box or Polytope for X and U).
    disturbance : :class:`BoxDisturbance` (W = E W_1 (+) W_2), or None (W = {0}).
    N : horizon. Q (n,n) >= 0, R (m,m) > 0: stage weights.
    options : :class:`TubeMPCOptions`.

    Attributes of interest: K, P, A_K, mrpi (ParametricMRPI or None), mrpi.report
    (s, alpha, epsilon), terminal (ScaledTerminalSet or None), status_counts.
    """

    def __init__(
        self,
        model,
        constraints: Constraints | None = None,
        disturbance: BoxDisturbance | None = None,
        N: int = 5,
        Q=None,
        R=None,
        options: TubeMPCOptions | None = None,
    ):
        o = options if options is not None else TubeMPCOptions()
        if not isinstance(o, TubeMPCOptions):
            raise ValueError("options must be a TubeMPCOptions")
        self.options = o
        A, B, E, C = _model_matrices(model)
        n, m, q, p = A.shape[0], B.shape[1], E.shape[1], C.shape[0]
        self.A, self.B, self.E, self.C = A, B, E, C
        self.n, self.m, self.q, self.p = n, m, q, p
        if not isinstance(N, (int, np.integer)) or isinstance(N, bool) or N < 1:
            raise ValueError(f"N must be an integer >= 1, got {N!r}")
        self.N = N = int(N)
        if Q is None or R is None:
            raise ValueError("Q and R are required")
        Q = as_array(Q, "Q", (n, n))
        R = as_array(R, "R", (m, m))
        constraints = constraints if constraints is not None else Constraints()
        if not isinstance(constraints, Constraints):
            raise ValueError("constraints must be a Constraints(x=..., u=...)")
        for name, val in (
            ("initial_constraint", o.initial_constraint),
            ("terminal", o.terminal),
            ("cost", o.cost),
        ):
            allowed = {
                "initial_constraint": ("inner", "rpi", "measured"),
                "terminal": ("polytope", "equality", "none"),
                "cost": ("offset_free", "paper"),
            }[name]
            if val not in allowed:
                raise ValueError(f"options.{name} must be one of {allowed}, got {val!r}")
        if disturbance is not None and not isinstance(disturbance, BoxDisturbance):
            raise ValueError("disturbance must be a BoxDisturbance or None")
        if disturbance is not None and disturbance.q != q:
            raise ValueError(f"disturbance.w1_halfwidths must have {q} entries (E has {q} columns)")
        for name in ("backoff", "eps_abs", "eps_rel", "candidate_tol", "aux_regularisation"):
            v = getattr(o, name)
            if v is None and name == "backoff":
                continue
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"options.{name} must be finite and >= 0")

        # ---- scaling --------------------------------------------------------------
        su = (
            _hull_scale(constraints.u, m)
            if o.input_scale is None
            else as_array(o.input_scale, "options.input_scale", (m,))
        )
        if o.state_scale is None:
            sx = _hull_scale(constraints.x, n)
            # unbounded state: the size of one step of the largest input, (|B| s_u)_i
            free = _hull_scale(constraints.x, n, unbounded=np.nan)
            step_size = np.abs(B) @ su
            pick = np.isnan(free) & (step_size > 0)
            sx[pick] = step_size[pick]
        else:
            sx = as_array(o.state_scale, "options.state_scale", (n,))
        if (sx <= 0).any() or (su <= 0).any():
            raise ValueError("options.state_scale / input_scale must be > 0")
        self.sx, self.su = sx, su

        # ---- gains --------------------------------------------------------------------
        if o.K is None:
            QK = Q if o.Q_K is None else as_array(o.Q_K, "options.Q_K", (n, n))
            RK = R if o.R_K is None else as_array(o.R_K, "options.R_K", (m, m))
            res = lqr(A, B, QK, RK, sx, su)
            K = res.K
            same = o.Q_K is None and o.R_K is None
            P = res.P if same else None
        else:
            K = as_array(o.K, "options.K", (m, n))
            P = None
        A_K = A + B @ K
        check_schur(A_K)
        if o.P is not None:
            P = as_array(o.P, "options.P", (n, n))
        elif P is None:
            P = lyapunov_terminal_weight(A, B, K, Q, R)
        self.K, self.P, self.A_K = K, P, A_K

        # ---- constraint rows ------------------------------------------------------------
        Fx, lox, hix = _rows(constraints.x, n, "constraints.x")
        Fu, lou, hiu = _rows(constraints.u, m, "constraints.u")
        self._X, self._U = constraints.x, constraints.u
        self.rx, self.ru = Fx.shape[0], Fu.shape[0]

        # ---- tube ------------------------------------------------------------------------
        use_tube = o.tube and disturbance is not None
        self.tube = use_tube
        init_mode = o.initial_constraint if use_tube else "measured"
        self.initial_mode = init_mode
        if use_tube:
            G0, hw_ref, c_W = disturbance.directions(E)
            self.mrpi = ParametricMRPI(
                A_K,
                G0,
                hw_ref,
                c_W,
                weights=o.mrpi_weights,
                eps_rel=o.mrpi_eps_rel,
                s=o.mrpi_s,
                state_scale=sx,
            )
            if init_mode == "measured" and np.any(c_W != 0):
                raise ValueError(
                    "initial_constraint='measured' needs a centred W (w1_centre = 0): "
                    "put the centre into the feed-forward w_mean_seq"
                )
            shift_x, Mx = self.mrpi.support_matrix(Fx)
            shift_u, Mu = self.mrpi.support_matrix(Fu @ K)
            self._hull_c, self._hull_M = self.mrpi.interval_hull_matrix()
            c_S = self.mrpi.c_S
        else:
            self.mrpi = None
            hw_ref = np.zeros(q + n)
            shift_x, Mx = np.zeros(self.rx), np.zeros((self.rx, q + n))
            shift_u, Mu = np.zeros(self.ru), np.zeros((self.ru, q + n))
            c_S = np.zeros(n)
            self._hull_c, self._hull_M = np.zeros(n), np.zeros((n, q + n))
        self.disturbance = disturbance
        self._hw_ref = hw_ref.copy()
        self._Mx, self._Mu = Mx, Mu
        self.c_S = c_S

        # normalised scaled rows: F x = (F diag(sx)) x^ ; divide by the row norm nu
        Fxh, Fuh = Fx * sx[None, :], Fu * su[None, :]
        nux = np.linalg.norm(Fxh, axis=1) if self.rx else np.zeros(0)
        nuu = np.linalg.norm(Fuh, axis=1) if self.ru else np.zeros(0)
        if (nux == 0).any() or (nuu == 0).any():
            raise ValueError("constraint rows must be non-zero")
        self._Fxn, self._Fun = Fxh / nux[:, None], Fuh / nuu[:, None]
        ix, iu = 1.0 / nux, 1.0 / nuu
        bo = 50.0 * max(o.eps_abs, o.eps_rel) if o.backoff is None else float(o.backoff)
        self.backoff = bo
        # per-step: ub = hi_base - Mxn @ hw, lb = lo_base + Mxn @ hw
        self._hix_base = np.where(np.isfinite(hix), (hix - shift_x) * ix - bo, _INF)
        self._lox_base = np.where(np.isfinite(lox), (lox - shift_x) * ix + bo, -_INF)
        self._hiu_base = np.where(np.isfinite(hiu), (hiu - shift_u) * iu - bo, _INF)
        self._lou_base = np.where(np.isfinite(lou), (lou - shift_u) * iu + bo, -_INF)
        self._Mxn, self._Mun = Mx * ix[:, None], Mu * iu[:, None]
        self._ix, self._iu = ix, iu

        # ---- scaled model, steady-state maps ----------------------------------------------
        Ah = A * sx[None, :] / sx[:, None]
        Bh = B * su[None, :] / sx[:, None]
        Eh = E / sx[:, None]
        self._EhT = Eh.T.copy()
        Gxr, Gxw, Gur, Guw = steady_state_operator(A, B, E, C)
        self._Gxr, self._Gxw, self._Gur, self._Guw = Gxr, Gxw, Gur, Guw
        self._GxrH, self._GxwHT = Gxr / sx[:, None], (Gxw / sx[:, None]).T.copy()
        self._GurH, self._GuwHT = Gur / su[:, None], (Guw / su[:, None]).T.copy()
        Kh = K * sx[None, :] / su[:, None]
        # ---- cost ------------------------------------------------------------------------
        Qh, Rh, Ph = Q * np.outer(sx, sx), R * np.outer(su, su), P * np.outer(sx, sx)
        cscale = 1.0 / max(np.abs(np.diag(Qh)).max(), np.abs(np.diag(Rh)).max(), 1e-300)
        self._cscale = cscale
        self._Qq, self._Rq, self._Pq = -2 * cscale * Qh, -2 * cscale * Rh, -2 * cscale * Ph
        self._paper_cost = o.cost == "paper"

        # ---- initial-set auxiliary variables -------------------------------------------------
        # x_t - x~_0 - c_S = G mu, |mu| <= L hw + off. In 'rpi' mode off = gamma v on the
        # tail generators: S (+) gamma F_m(B_v) is still RPI (same proof as S) and absorbs
        # solver round-off of up to gamma (1 - alpha_m) in the v-norm per step, so that the
        # shifted plan stays feasible at the constraint boundary; its effect on the
        # constraints, gamma sum_j |d A_K^j| v, is at most half the backoff.
        self.gamma = 0.0
        if init_mode in ("inner", "rpi"):
            which = "full" if init_mode == "rpi" else o.initial_set_order
            Gmu, Lmu = self.mrpi.generators(which)
            off = np.zeros(Gmu.shape[1])
            if init_mode == "rpi" and bo > 0:
                mr = self.mrpi
                Dn = np.vstack([self._Fxn / sx[None, :], (self._Fun / su[None, :]) @ K])
                tail = sum(np.abs(Dn @ mr.powers[j]) for j in range(mr.m_tail)) @ mr.v
                self.gamma = 0.5 * bo / max(float(tail.max()), 1e-300) if tail.size else 0.0
                ntail = mr.m_tail * n
                off[-ntail:] = self.gamma * np.tile(mr.v, mr.m_tail)
            mask = np.zeros(q + n, dtype=bool)
            mask[:q] = True  # w1 half-widths may change every step
            mask[q:] = hw_ref[q:] > 0  # L2 is fixed
            keep = (np.abs(Gmu).max(axis=0) > 0) & (((Lmu[:, mask] > 0).any(axis=1)) | (off > 0))
            Gmu, Lmu, off = Gmu[:, keep], Lmu[keep], off[keep]
            smu = Lmu @ hw_ref + off
            smu = np.where(smu > 0, smu, 1.0)
            self._Gmuh = Gmu * smu[None, :] / sx[:, None]
            self._Lmun = Lmu / smu[:, None]
            self._mu_offn = off / smu
        else:
            self._Gmuh = np.zeros((n, 0))
            self._Lmun = np.zeros((0, q + n))
            self._mu_offn = np.zeros(0)
        nmu = self._Gmuh.shape[1]
        self.n_aux = nmu

        # ---- terminal set -----------------------------------------------------------------
        self.terminal = None
        nf = 0
        if o.terminal == "polytope":
            self._setup_terminal(Ah, Bh, Kh, constraints)
            nf = self.terminal.D.shape[0]
        elif o.terminal == "equality":
            nf = n

        # ---- QP structure -------------------------------------------------------------------
        nX, nU = n * (N + 1), m * N
        self._nX, self._nU = nX, nU
        nz = nX + nU + nmu
        blocks, row = [], 0
        sl = {}

        def add(name, mat):
            nonlocal row
            blocks.append(mat)
            sl[name] = slice(row, row + mat.shape[0])
            row += mat.shape[0]

        I_n = sp.identity(n, format="csr")
        # dynamics: x_{k+1} - Ah x_k - Bh u_k = Eh w_k
        Sx_next = sp.hstack([sp.csr_matrix((nX - n, n)), sp.identity(nX - n)])
        Sx_cur = sp.hstack([sp.identity(nX - n), sp.csr_matrix((nX - n, n))])
        dyn = sp.hstack(
            [
                Sx_next - sp.kron(sp.identity(N), Ah) @ Sx_cur,
                -sp.kron(sp.identity(N), Bh),
                sp.csr_matrix((N * n, nmu)),
            ]
        )
        add("dyn", dyn)
        init = sp.hstack([I_n, sp.csr_matrix((n, nX - n + nU)), sp.csr_matrix(self._Gmuh)])
        add("init", init)
        if nmu:
            add("mu", sp.hstack([sp.csr_matrix((nmu, nX + nU)), sp.identity(nmu)]))
        if self.rx:
            add(
                "x",
                sp.hstack(
                    [
                        sp.kron(sp.identity(N + 1), self._Fxn),
                        sp.csr_matrix((self.rx * (N + 1), nU + nmu)),
                    ]
                ),
            )
        if self.ru:
            add(
                "u",
                sp.hstack(
                    [
                        sp.csr_matrix((self.ru * N, nX)),
                        sp.kron(sp.identity(N), self._Fun),
                        sp.csr_matrix((self.ru * N, nmu)),
                    ]
                ),
            )
        if nf:
            D = self.terminal.D if o.terminal == "polytope" else np.eye(n)
            add(
                "term",
                sp.hstack(
                    [sp.csr_matrix((nf, n * N)), sp.csr_matrix(D), sp.csr_matrix((nf, nU + nmu))]
                ),
            )
            self._Dterm = D
        Aqp = sp.vstack(blocks, format="csc")
        Pqp = sp.block_diag(
            [
                sp.kron(sp.identity(N), Qh),
                Ph,
                sp.kron(sp.identity(N), Rh),
                o.aux_regularisation * sp.identity(nmu) / (2 * cscale),
            ],
            format="csc",
        ) * (2 * cscale)
        Pqp = sp.triu(Pqp, format="csc")
        self._sl = sl
        self._nz, self._nrows = nz, row
        self._drop_x0_rows = init_mode == "measured"  # x~_0 = x_t: X-bar at k=0 is no decision
        self._build_affine_map()
        y0 = self._y0
        ys = self._ys
        self._solver = osqp.OSQP()
        self._solver.setup(
            Pqp,
            y0[ys["q"]].copy(),
            Aqp,
            np.minimum(y0[ys["l"]], y0[ys["u"]]),
            np.maximum(y0[ys["l"]], y0[ys["u"]]),
            verbose=False,
            polishing=False,
            warm_starting=True,
            eps_abs=o.eps_abs,
            eps_rel=o.eps_rel,
            max_iter=o.max_iter,
            check_termination=o.check_termination,
            adaptive_rho_interval=o.adaptive_rho_interval,
            rho=o.rho,
            eps_prim_inf=o.eps_infeasible,
            eps_dual_inf=o.eps_infeasible,
            **({"time_limit": float(o.time_limit)} if o.time_limit > 0 else {}),
        )
        self._fast = None
        if o.fast_api:
            core = getattr(self._solver, "_solver", None)
            if core is not None and all(
                hasattr(core, a) for a in ("update_data_vec", "solve", "info", "solution")
            ):
                self._fast = core
        self._Pqp, self._Aqp = Pqp, Aqp

        # ---- run-time state --------------------------------------------------------------------
        self._plan_z = None  # last scaled QP solution (optimal plan) ...
        self._plan_y = None  # ... and its data vector (references x_r,N, u_r,N)
        self._plan_w = None  # w_bar_{N-1} of that plan
        self._plan_XU = None  # (X, U, x_rN, u_rN, w) unscaled, after candidate shifts
        self._plan_h1 = None
        self._forced: list[str] = []
        self._cold = True
        self.status_counts = {s.value: 0 for s in StepStatus}
        self.fallback_count = 0
        self._ubox = isinstance(constraints.u, Box)
        if isinstance(constraints.u, Polytope):
            self._u_interior = constraints.u.chebyshev_centre()[0]

    # ------------------------------------------------------------------ set-up helpers
    def _setup_terminal(self, Ah, Bh, Kh, constraints):
        o, n = self.options, self.n
        A_Kh = Ah + Bh @ Kh
        # one-sided rows in xi^ space: state rows (upper, lower), input rows times K^
        finite_up_x = self._hix_base < _INF
        finite_lo_x = self._lox_base > -_INF
        finite_up_u = self._hiu_base < _INF
        finite_lo_u = self._lou_base > -_INF
        FuK = self._Fun @ Kh
        H = np.vstack(
            [self._Fxn[finite_up_x], -self._Fxn[finite_lo_x], FuK[finite_up_u], -FuK[finite_lo_u]]
        )
        self._term_sel = np.concatenate([finite_up_x, finite_lo_x, finite_up_u, finite_lo_u])
        if H.shape[0] == 0:
            raise ValueError("terminal='polytope' needs constraints; use terminal='none'")
        # design point
        if o.terminal_design_point is not None:
            r0, w0 = o.terminal_design_point
            r0 = as_array(r0, "terminal_design_point[0]", (self.p,))
            w0 = as_array(w0, "terminal_design_point[1]", (self.q,))
            xc = (self._Gxr @ r0 + self._Gxw @ w0) / self.sx
            uc = (self._Gur @ r0 + self._Guw @ w0) / self.su
        else:
            xc = self._chebyshev_scaled(self._Fxn, self._lox_base, self._hix_base, n)
            uc = self._chebyshev_scaled(self._Fun, self._lou_base, self._hiu_base, self.m)
        b_ref = self._terminal_b(xc, uc, self._hw_ref)
        if (b_ref <= 0).any():
            raise ValueError(
                "terminal set: the design point violates the tightened constraints (tube too "
                "large for X, U or bad terminal_design_point)"
            )
        self.terminal = ScaledTerminalSet(A_Kh, H, b_ref, k_max=o.terminal_k_max)

    @staticmethod
    def _chebyshev_scaled(F, lo, hi, dim):
        if F.shape[0] == 0:
            return np.zeros(dim)
        up, dn = hi < _INF, lo > -_INF
        Pt = Polytope(np.vstack([F[up], -F[dn]]), np.concatenate([hi[up], -lo[dn]]))
        try:
            return Pt.chebyshev_centre()[0]
        except ValueError:
            raise ValueError(
                "tightened constraint set is empty: the tube S is larger than X or "
                "U allows (reduce the disturbance set or relax the constraints)"
            ) from None

    def _terminal_b(self, xh_r, uh_r, hw):
        mx = self._Mxn @ hw
        mu = self._Mun @ hw
        Fx = self._Fxn @ xh_r
        Fu = self._Fun @ uh_r
        bb = np.concatenate(
            [
                self._hix_base - mx - Fx,
                Fx - self._lox_base - mx,
                self._hiu_base - mu - Fu,
                Fu - self._lou_base - mu,
            ]
        )
        return bb[self._term_sel]

    # ------------------------------------------------------------------ per-step data
    def _affine_reference(self, x, r, W, h1):
        """Everything the QP needs, as a plain (slow, readable) function of the data.

        Returns the vector y = [l; u; q; b_term; z_ref; margins_x; margins_u] *without*
        the terminal scaling theta (added to the terminal rows of u afterwards). It is
        affine in d = [x; r; vec(W); h1]; ``_build_affine_map`` tabulates it once as
        y = y0 + My d, which is what :meth:`step` evaluates (one mat-vec).
        """
        N, n, q = self.N, self.n, self.q
        hw = self._hw_ref.copy()
        hw[:q] = h1
        sl = self._sl
        lo = np.zeros(self._nrows)
        up = np.zeros(self._nrows)
        qv = np.zeros(self._nz)
        mx = self._Mxn @ hw
        mu = self._Mun @ hw
        # steady-state references (scaled): x_r,k, u_r,k from r and w_bar_k (k = N: w_bar_{N-1})
        Xr = np.empty((N + 1, n))
        Xr[:N] = W @ self._GxwHT + self._GxrH @ r
        Xr[N] = Xr[N - 1]
        Ur = W @ self._GuwHT + self._GurH @ r
        # dynamics: x^_{k+1} - A^ x^_k - B^ u^_k = E^ w_bar_k
        d = (W @ self._EhT).ravel()
        lo[sl["dyn"]] = d
        up[sl["dyn"]] = d
        # initial constraint
        xh = x / self.sx
        if self.initial_mode == "measured":
            lo[sl["init"]] = xh
            up[sl["init"]] = xh
        else:
            rhs = xh - self.c_S / self.sx
            lo[sl["init"]] = rhs
            up[sl["init"]] = rhs
            if self.n_aux:
                bm = self._Lmun @ hw + self._mu_offn
                lo[sl["mu"]] = -bm
                up[sl["mu"]] = bm
        if self.rx:
            ub = np.tile(self._hix_base - mx, N + 1)
            lb = np.tile(self._lox_base + mx, N + 1)
            if self._drop_x0_rows:
                ub[: self.rx] = _INF
                lb[: self.rx] = -_INF
            up[sl["x"]] = ub
            lo[sl["x"]] = lb
        if self.ru:
            up[sl["u"]] = np.tile(self._hiu_base - mu, N)
            lo[sl["u"]] = np.tile(self._lou_base + mu, N)
        b = np.zeros(0)
        if self.terminal is not None:
            b = self._terminal_b(Xr[N], Ur[N - 1], hw)
            up[sl["term"]] = self._Dterm @ Xr[N]  # + theta, added in step()
            lo[sl["term"]] = -_INF
        elif "term" in sl:  # x~_N = x_r,N
            up[sl["term"]] = Xr[N]
            lo[sl["term"]] = Xr[N]
        # cost: q = -2 c [Q^ x^_r,k ; P^ x^_r,N ; R^ u^_r,k]
        qx = np.vstack([Xr[:N] @ self._Qq, Xr[N] @ self._Pq])
        qu = np.zeros_like(Ur) if self._paper_cost else Ur @ self._Rq
        qv[: self._nX] = qx.ravel()
        qv[self._nX : self._nX + self._nU] = qu.ravel()
        zref = np.concatenate([Xr.ravel(), Ur.ravel()])
        return np.concatenate([lo, up, qv, b, zref, self._Mx @ hw, self._Mu @ hw])

    def _build_affine_map(self):
        N, n, p, q = self.N, self.n, self.p, self.q
        nd = n + p + N * q + q
        self._ds = {
            "x": slice(0, n),
            "r": slice(n, n + p),
            "W": slice(n + p, n + p + N * q),
            "h1": slice(n + p + N * q, nd),
        }

        def f(dvec):
            return self._affine_reference(
                dvec[:n],
                dvec[n : n + p],
                dvec[n + p : n + p + N * q].reshape(N, q),
                dvec[n + p + N * q :],
            )

        d0 = np.zeros(nd)
        y0 = f(d0)
        M = np.empty((y0.shape[0], nd))
        for j in range(nd):
            dj = d0.copy()
            dj[j] = 1.0
            M[:, j] = f(dj) - y0
        const = np.abs(y0) >= 0.5 * _INF  # +-infinite bounds: constant rows
        M[const] = 0.0
        M[np.abs(M) < 1e-14 * max(1.0, np.abs(M).max())] = 0.0
        self._y0, self._My = y0, M
        nr, nz = self._nrows, self._nz
        nb = self.terminal.h.shape[0] if self.terminal is not None else 0
        o = 0
        ys = {}
        for name, size in (
            ("l", nr),
            ("u", nr),
            ("q", nz),
            ("b", nb),
            ("zref", self._nX + self._nU),
            ("mx", self.rx),
            ("mu", self.ru),
        ):
            ys[name] = slice(o, o + size)
            o += size
        if self.terminal is not None:
            t = self._sl["term"]
            ys["term_u"] = slice(ys["u"].start + t.start, ys["u"].start + t.stop)
        self._ys = ys
        self._ys_q, self._ys_l, self._ys_u, self._ys_b = ys["q"], ys["l"], ys["u"], ys["b"]
        self._ys_tu = ys.get("term_u")
        self._ys_zref, self._ys_mx, self._ys_mu = ys["zref"], ys["mx"], ys["mu"]
        self._ds_h1 = self._ds["h1"]
        self._iu0 = slice(self._nX, self._nX + self.m)
        self._accept_inaccurate = bool(self.options.accept_inaccurate)
        self._prim_res_ok = 0.25 * self.backoff
        self._d = np.zeros(nd)
        self._d[self._ds["h1"]] = self._hw_ref[:q]
        self._dW = self._d[self._ds["W"]].reshape(N, q)

    def qp_vectors(self, x_t, r, w_mean_seq=None, w1_halfwidths=None):
        """(q, l, u, theta) of the QP for the given data, by the readable reference path."""
        x, r, W, h1 = self._parse_step(x_t, r, w_mean_seq, w1_halfwidths)
        y = self._affine_reference(x, r, W, h1)
        ys = self._ys
        theta = np.nan
        if self.terminal is not None:
            theta = self.terminal.theta(y[ys["b"]])
            y[ys["term_u"]] += theta
        return y[ys["q"]], y[ys["l"]], y[ys["u"]], theta

    def force_failure(self, kind: str, times: int = 1) -> None:
        """Make the next ``times`` solves fail (tests of the fallbacks).

        kind: 'infeasible' (status overridden to primal infeasible), 'max_iter'
        (status overridden to max-iterations), 'non_finite' (solution replaced by NaN),
        'no_candidate' (infeasible and the stored plan dropped: ancillary law).
        """
        if kind not in _FORCEABLE:
            raise ValueError(f"kind must be one of {_FORCEABLE}, got {kind!r}")
        self._forced.extend([kind] * int(times))

    def reset(self) -> None:
        """Forget the stored plan (the next fallback is the ancillary law)."""
        self._plan_z = None
        self._plan_y = None
        self._plan_XU = None

    def _parse_step(self, x_t, r, w_mean_seq, w1_halfwidths):
        """Validated (x, r, W, h1) copies (slow path, used by qp_vectors)."""
        n, q, N = self.n, self.q, self.N
        x = as_array(x_t, "x_t", (n,))
        r = as_array(r, "r", (self.p,))
        if w_mean_seq is None:
            W = np.zeros((N, q))
        else:
            W = as_array(w_mean_seq, "w_mean_seq", None)
            if W.shape == (q,):
                W = np.tile(W, (N, 1))
            elif W.shape != (N, q):
                raise ValueError(f"w_mean_seq must have shape ({N}, {q}) or ({q},), got {W.shape}")
        if w1_halfwidths is None:
            h1 = self._hw_ref[:q].copy()
        else:
            h1 = as_array(w1_halfwidths, "w1_halfwidths", (q,))
            if (h1 < 0).any():
                raise ValueError("w1_halfwidths must be >= 0")
        return x, r, W, h1

    def _load_data(self, x_t, r, w_mean_seq, w1_halfwidths):
        """Write the step data into the preallocated d = [x; r; vec(W); h1] (fast path)."""
        n, q, N = self.n, self.q, self.N
        d, ds = self._d, self._ds
        x = np.asarray(x_t, dtype=float)
        if x.shape != (n,):
            raise ValueError(f"x_t must have shape ({n},), got {x.shape}")
        d[ds["x"]] = x
        r = np.asarray(r, dtype=float)
        if r.shape != (self.p,):
            raise ValueError(f"r must have shape ({self.p},), got {r.shape}")
        d[ds["r"]] = r
        if w_mean_seq is None:
            self._dW[:] = 0.0
        else:
            W = np.asarray(w_mean_seq, dtype=float)
            if W.shape != (N, q) and W.shape != (q,):
                raise ValueError(f"w_mean_seq must have shape ({N}, {q}) or ({q},), got {W.shape}")
            self._dW[:] = W
        if w1_halfwidths is None:
            d[ds["h1"]] = self._hw_ref[:q]
        else:
            h = np.asarray(w1_halfwidths, dtype=float)
            if h.shape != (q,):
                raise ValueError(f"w1_halfwidths must have shape ({q},), got {h.shape}")
            if q and not h.min() >= 0.0:  # also catches NaN
                raise ValueError("w1_halfwidths must be >= 0 and not NaN")
            d[ds["h1"]] = h
        if not math.isfinite(d.sum()):
            for name in ("x", "r", "W", "h1"):
                if not np.isfinite(d[ds[name]]).all():
                    arg = {"x": "x_t", "r": "r", "W": "w_mean_seq", "h1": "w1_halfwidths"}[name]
                    raise ValueError(f"{arg} must be finite")
        return x

    def step(self, x_t, r, w_mean_seq=None, w1_halfwidths=None) -> StepResult:
        """One control step (Algorithm 1, steps 2-7).

        x_t (n,): measured state. r (p,): reference for C x. w_mean_seq (N, q) or (q,):
        predicted disturbance mean w_bar_0..w_bar_{N-1} (feed-forward; None = 0). Beyond
        the horizon the mean is held at w_bar_{N-1} (terminal steady state).
        w1_halfwidths (q,): current half-widths of W_1 (LRMPC: GP radius + Delta mu);
        None = the design value.

        Returns a :class:`StepResult`. If OSQP does not return a finite solution with
        status 'solved', the Theorem 1 candidate (previous plan shifted by one, terminal
        law appended, eq. (nextsol)) is applied if it exists and the measured state is
        inside its tube; otherwise the ancillary law u_r + K (x - x_r), saturated to U.
        """
        t0 = time.perf_counter()
        x = self._load_data(x_t, r, w_mean_seq, w1_halfwidths)
        y = self._My @ self._d
        y += self._y0
        theta = math.nan
        if self.terminal is not None:
            b = y[self._ys_b]
            b *= self.terminal.inv_h
            theta = max(0.0, float(b.min()))
            y[self._ys_tu] += theta
        qv = y[self._ys_q]
        cold = self._cold
        if cold:
            self._solver.update_settings(
                max_iter=max(self.options.max_iter_cold, self.options.max_iter)
            )
        fast = self._fast
        if fast is not None:
            fast.update_data_vec(q=qv, l=y[self._ys_l], u=y[self._ys_u])
            fast.solve()
            info = fast.info
            z = fast.solution.x
        else:
            self._solver.update(q=qv, l=y[self._ys_l], u=y[self._ys_u])
            res = self._solver.solve(raise_error=False)
            info = res.info
            z = res.x
        status_val = info.status_val
        if cold:
            self._solver.update_settings(max_iter=self.options.max_iter)
            self._cold = False
        solver_status = None
        forced = False
        if self._forced:
            status_val, z, solver_status = self._apply_forced(status_val, z)
            forced = status_val != _SOLVED
        ok = not forced and (
            status_val == _SOLVED
            or (
                status_val in _NEAR_SOLVED
                and (
                    info.prim_res <= self._prim_res_ok
                    or (self._accept_inaccurate and status_val == _SOLVED_INACCURATE)
                )
            )
        )
        n = self.n
        if ok:
            x0 = z[:n] * self.sx
            u0 = z[self._iu0] * self.su
            u = u0 + self.K @ (x - x0)
            ok = all(map(math.isfinite, u))
            if not ok and solver_status is None:
                solver_status = "OSQP_SOLVED_NON_FINITE"
        zref = y[self._ys_zref]
        if ok:
            status = StepStatus.OPTIMAL
            self._plan_z = z
            self._plan_y = y
            self._plan_w = self._dW[-1].copy()
            self._plan_XU = None
            self._plan_h1 = self._d[self._ds_h1].copy()
            objective = (info.obj_val - 0.5 * float(qv[: zref.shape[0]] @ zref)) / self._cscale
            self.status_counts["optimal"] += 1
        else:
            nX = self._nX
            Xr = zref[:nX].reshape(self.N + 1, n)
            Ur = zref[nX:].reshape(self.N, self.m)
            u, x0, u0, status = self._fallback(x, Xr, Ur, self._dW.copy())
            objective = math.nan
            self.fallback_count += 1
            self.status_counts[status.value] += 1
        if solver_status is None:
            solver_status = _STATUS_NAMES.get(int(status_val), str(status_val))
        return StepResult(
            u=u,
            x_nom_0=x0,
            u_nom_0=u0,
            status=status,
            solver_status=solver_status,
            solve_time_us=info.solve_time * 1e6,
            step_time_us=(time.perf_counter() - t0) * 1e6,
            iterations=info.iter,
            margins_x=y[self._ys_mx],
            margins_u=y[self._ys_mu],
            objective=objective,
            theta_f=theta,
            fallback_count=self.fallback_count,
        )

    def _apply_forced(self, status_val, z):
        kind = self._forced.pop(0)
        if kind == "non_finite":
            z = np.full(self._nz, np.nan)
        elif kind == "max_iter":
            status_val = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)
        else:
            status_val = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE)
            if kind == "no_candidate":
                self.reset()
        return status_val, z, f"forced:{kind}"

    # ------------------------------------------------------------------ fallbacks
    def _plan_unscaled(self):
        """(X, U, x_r,N, u_r,N, w_bar) of the stored plan in original units, or None."""
        if self._plan_XU is not None:
            return self._plan_XU
        if self._plan_z is None:
            return None
        z = self._plan_z
        N, n, m, nX = self.N, self.n, self.m, self._nX
        X = z[:nX].reshape(N + 1, n) * self.sx
        U = z[nX : nX + m * N].reshape(N, m) * self.su
        zref = self._plan_y[self._ys_zref]
        xrN = zref[N * n : nX] * self.sx
        urN = zref[nX + (N - 1) * m :] * self.su
        return X, U, xrN, urN, self._plan_w

    def _fallback(self, x, Xr, Ur, W):
        """Theorem 1 candidate if available and consistent, else saturated ancillary law.

        The candidate (eq. (nextsol)) is the stored plan shifted by one step with the
        terminal law of *that* plan appended, u~_N = u_r,N + K (x~_N - x_r,N), so it is
        exactly the feasible continuation of Theorem 1 even if r or w_bar changed since.
        It is used if it is finite and the measured error x_t - x~_0 lies in the interval
        hull of the tube S of the plan (a disturbance outside W breaks the guarantee).
        """
        plan = self._plan_unscaled()
        if plan is not None:
            X, U, xrN, urN, wl = plan
            N = self.N
            uN = urN + self.K @ (X[N] - xrN)  # terminal law (Lemma 1)
            xN1 = self.A @ X[N] + self.B @ uN + self.E @ wl
            Xc = np.vstack([X[1:], xN1])
            Uc = np.vstack([U[1:], uN])
            e = x - Xc[0]
            ok = bool(np.isfinite(Xc).all() and np.isfinite(Uc).all())
            if ok and self.tube:
                hw = self._hw_ref.copy()
                hw[: self.q] = self._plan_h1
                half = self._hull_M @ hw
                tol = (self.options.candidate_tol + self.backoff) * self.sx
                ok = bool((np.abs(e - self._hull_c) <= half + tol).all())
            if ok:
                self._plan_XU = (Xc, Uc, xrN, urN, wl)
                self._plan_z = None
                u = self._saturate(Uc[0] + self.K @ e)
                self._solver.warm_start(x=self._scaled_plan(Xc, Uc))
                return u, Xc[0].copy(), Uc[0].copy(), StepStatus.CANDIDATE
        # ancillary / terminal law around the current steady state of stage 0
        xr0 = Xr[0] * self.sx
        ur0 = Ur[0] * self.su
        u = self._saturate(ur0 + self.K @ (x - xr0))
        if not np.isfinite(u).all():  # cannot happen with finite data; last resort
            u = np.zeros(self.m) if self._U is None else self._saturate(np.zeros(self.m))
        self.reset()
        self._cold = True
        return u, x.copy(), u.copy(), StepStatus.ANCILLARY

    def _scaled_plan(self, Xc, Uc):
        z = np.zeros(self._nz)
        z[: self._nX] = (Xc / self.sx).ravel()
        z[self._nX : self._nX + self._nU] = (Uc / self.su).ravel()
        return z

    def _saturate(self, u):
        U = self._U
        if U is None:
            return u
        if self._ubox:
            return np.clip(u, U.lo, U.hi)
        # radial scaling towards an interior point of the polytope U
        c = self._u_interior
        dlt = u - c
        Fd = U.F @ dlt
        slack = U.f - U.F @ c
        pos = Fd > 0
        lam = 1.0 if not pos.any() else min(1.0, float(np.min(slack[pos] / Fd[pos])))
        return c + max(lam, 0.0) * dlt

    # ------------------------------------------------------------------ conveniences
    def tightened_sets(self, w1_halfwidths=None):
        """(X-bar, U-bar) as Polytopes in original units for the given half-widths (checks)."""
        hw = self._hw_ref.copy()
        if w1_halfwidths is not None:
            hw[: self.q] = as_array(w1_halfwidths, "w1_halfwidths", (self.q,))
        Fx = self._Fxn / self.sx[None, :]
        Fu = self._Fun / self.su[None, :]
        mx, mu = self._Mxn @ hw, self._Mun @ hw
        ub_x, lb_x = self._hix_base - mx, self._lox_base + mx
        ub_u, lb_u = self._hiu_base - mu, self._lou_base + mu

        def poly(F, lb, ub):
            up, dn = ub < _INF, lb > -_INF
            return Polytope(np.vstack([F[up], -F[dn]]), np.concatenate([ub[up], -lb[dn]]))

        return poly(Fx, lb_x, ub_x), poly(Fu, lb_u, ub_u)

    def steady_state(self, r, w_bar=None):
        """(x_r, u_r) with x_r = A x_r + B u_r + E w_bar, C x_r = r."""
        r = as_array(r, "r", (self.p,))
        w = np.zeros(self.q) if w_bar is None else as_array(w_bar, "w_bar", (self.q,))
        return self._Gxr @ r + self._Gxw @ w, self._Gur @ r + self._Guw @ w

    @property
    def qp_size(self):
        """(variables, constraint rows, nnz(P), nnz(A)) of the OSQP problem."""
        return self._nz, self._nrows, self._Pqp.nnz, self._Aqp.nnz
