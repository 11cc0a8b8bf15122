"""Eq. (OptimFinal) as a sparse QP on OSQP, re-tightened every step by one mat-vec.

Decision variables (scaled, x = diag(s_x) x^, u = diag(s_u) u^; mu scaled by its design
bound): z = [x~_0..x~_N, u~_0..u~_{N-1}, mu]. The problem solved every step:

    min  sum_{k<N} ||x~_k - x_r,k||_Q^2 + ||u~_k - u_r,k||_R^2 + ||x~_N - x_r,N||_P^2
    s.t. x~_{k+1} = A x~_k + B u~_k + E w_bar_k                (nominal model + feed-forward)
         x_t - x~_0 - c_S = G mu,  |mu| <= L hw + offset       (x_t - x~_0 in Omega_0)
         x~_k in X (-) S,  u~_k in U (-) K S                   (eq. (constraints))
         D (x~_N - x_r,N) <= theta                             (X_f = theta O, Lemma 1)

The cost is normalised by its largest diagonal entry, plus ``aux_regularisation``
||mu^||^2 (a tie-breaker: mu has no cost and a non-unique decomposition). ``cost='paper'``
drops u_r,k (the literal ||u~_k||_R^2). The steady states (x_r,k, u_r,k) follow from r
and w_bar_k (k = N: w_bar_{N-1}); with ``stage_reference='trajectory'`` the stage cost
tracks instead the nominal trajectory closest to them under the previewed w_bar_k
(stage_reference.py), while x_r,N, the terminal set and the fallbacks keep the steady
states.

P and A are fixed. Everything that changes (the bounds l, u and the linear cost q) is an
affine function of the step data d (step_data.py), tabulated once as ``y = y0 + M_y d``
by probing the readable :meth:`TubeQP.vectors`; y also carries the margins M hw of the
re-tightening and the references. The terminal scale theta = min_i b_i(t) / h_O(H_i) is
the only non-linear piece. A step: :meth:`TubeQP.update` (mat-vec, theta), then
:meth:`TubeQP.solve` (OSQP from the warm start) -> :class:`QPSolution`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from lrmpc_ros.tube.condensing import Condensing
from lrmpc_ros.tube.daqp_solver import DAQPSolver
from lrmpc_ros.tube.design import TubeDesign
from lrmpc_ros.tube.options import TubeMPCOptions
from lrmpc_ros.tube.osqp_solver import INFINITY, OSQPSolver
from lrmpc_ros.tube.stage_reference import TrajectoryReference
from lrmpc_ros.tube.step_data import StepData

__all__ = ["FORCEABLE", "PlanLayout", "QPSolution", "TubeQP"]

#: kinds of forced failure (tests of the fallbacks), see :meth:`TubeQP.force_failure`
FORCEABLE = ("infeasible", "max_iter", "non_finite", "no_candidate")


@dataclass(frozen=True)
class PlanLayout:
    """Where x~_k, u~_k sit in z and x_r,k, u_r,k in the references, and their scaling."""

    N: int
    n: int
    m: int
    n_z: int
    sx: np.ndarray
    su: np.ndarray

    def unscale(self, z):
        """(X (N+1, n), U (N, m)) of the solution z in original units."""
        N, n, m = self.N, self.n, self.m
        nX = n * (N + 1)
        X = z[:nX].reshape(N + 1, n) * self.sx
        U = z[nX : nX + m * N].reshape(N, m) * self.su
        return X, U

    def terminal_reference(self, zref):
        """(x_r,N, u_r,N) of the references zref in original units."""
        N, n, m = self.N, self.n, self.m
        nX = n * (N + 1)
        return zref[N * n : nX] * self.sx, zref[nX + (N - 1) * m :] * self.su

    def scale(self, X, U) -> np.ndarray:
        """z of a plan (X, U) in original units, mu = 0 (a warm start)."""
        nX, nU = self.n * (self.N + 1), self.m * self.N
        z = np.zeros(self.n_z)
        z[:nX] = (X / self.sx).ravel()
        z[nX : nX + nU] = (U / self.su).ravel()
        return z


@dataclass(slots=True)
class QPSolution:
    """One solve of eq. (OptimFinal).

    accepted: the plan may be applied (still check that the input is finite). status:
    the solver's status name, or ``forced:<kind>``; forced: that kind or None.
    iterations: the solver's; qp_time_us: the wall time of the call into it. x_nom_0,
    u_nom_0: x~*_0, u~*_0 (None unless accepted). v: the solver's variables (z itself,
    or the condensed v with z = T v + s).
    :attr:`z` and :attr:`objective` (the cost of eq. (OptimFinal), nan unless accepted)
    are computed when asked for: a step needs only x~*_0 and u~*_0.
    """

    accepted: bool
    status: str
    forced: str | None
    iterations: int
    qp_time_us: float
    x_nom_0: np.ndarray | None
    u_nom_0: np.ndarray | None
    v: np.ndarray
    condensing: Condensing | None
    zref: np.ndarray
    layout: PlanLayout
    #: (the solver's objective, s or None, q_z, cost scale c)
    cost_terms: tuple

    @property
    def z(self) -> np.ndarray:
        """z = [x~^_0..x~^_N, u~^_0..u~^_{N-1}, mu^] of this solution (scaled units)."""
        if self.condensing is None:
            return self.v
        return self.condensing.full(self.v, self.cost_terms[1])

    @property
    def objective(self) -> float:
        """The cost of eq. (OptimFinal): the sparse objective 1/2 z^T P z + q_z^T z (the
        condensed one plus its constant 1/2 s^T P s + q_z^T s), without its
        normalisation c and with the constant of the references added back."""
        if not self.accepted:
            return math.nan
        value, s, q_z, cscale = self.cost_terms
        if s is not None:
            value += 0.5 * float(s @ (self.condensing.P_full @ s)) + float(q_z @ s)
        zref = self.zref
        return (value - 0.5 * float(q_z[: zref.shape[0]] @ zref)) / cscale

    def plan(self):
        """(X, U, x_r,N, u_r,N) of this solution in original units."""
        return (*self.layout.unscale(self.z), *self.layout.terminal_reference(self.zref))


class TubeQP:
    """The sparse QP of a :class:`TubeDesign` with its OSQP solver (module docstring).

    ``update(d)`` re-tightens for the step data d, ``solve()`` returns a
    :class:`QPSolution`; ``warm_start`` / ``cold_start`` prepare the next solve.
    """

    def __init__(self, design: TubeDesign, data: StepData, options: TubeMPCOptions):
        self._design = design
        self._paper_cost = options.cost == "paper"
        self._scale_cost()
        self._scale_references()
        self._trajectory = None
        if options.stage_reference == "trajectory":
            self._trajectory = TrajectoryReference(
                design.scaled.A,
                design.scaled.B,
                design.scaled.E,
                self._Qh,
                self._Rh,
                design.N,
                options.reference_input_weight,
            )
        self._scale_initial_set()
        self._build_constraint_matrix()
        self._build_cost_matrix(options.aux_regularisation)
        self.layout = PlanLayout(design.N, design.n, design.m, self._nz, design.sx, design.su)
        self._tabulate(data)
        self.condensing: Condensing | None = None
        if options.formulation == "condensed":
            self._condense()
        self.solver = self._make_solver(options)
        # the rows of z with x~_0 and u~_0 (the plan's first input)
        self._first_rows = np.r_[0 : design.n, self._nX : self._nX + design.m]
        self._T_first = (
            None
            if self.condensing is None
            else np.ascontiguousarray(self.condensing.T[self._first_rows])
        )
        # column-major: the mat-vec of update() reads M_y by columns (faster gemv)
        self._My = np.asfortranarray(self._My)
        terminal = design.terminal
        self._inv_h = None if terminal is None else terminal.inv_h
        self._b_rows = self._ys["b"]
        self._term_upper = self._ys.get("term_u")
        self._forced: list[str] = []
        self._y = self._y0.copy()
        self.theta = math.nan

    # ------------------------------------------------------------------ set-up
    def _scale_cost(self) -> None:
        """Q^, R^, P^ in scaled coordinates, normalised by c = 1 / (largest diagonal)."""
        ds = self._design
        sx, su = ds.sx, ds.su
        self._Qh = ds.Q * np.outer(sx, sx)
        self._Rh = ds.R * np.outer(su, su)
        self._Ph = ds.P * np.outer(sx, sx)
        cscale = 1.0 / max(np.abs(np.diag(self._Qh)).max(), np.abs(np.diag(self._Rh)).max(), 1e-300)
        self._cscale = cscale
        # linear cost q = -2 c [Q^ x^_r,k ; P^ x^_r,N ; R^ u^_r,k]
        self._Qq, self._Rq, self._Pq = (
            -2 * cscale * self._Qh,
            -2 * cscale * self._Rh,
            -2 * cscale * self._Ph,
        )

    def _scale_references(self) -> None:
        """The steady-state maps and E^ in scaled coordinates (transposed for W @ ...)."""
        ds = self._design
        sx, su = ds.sx, ds.su
        self._GxrH = ds.Gxr / sx[:, None]
        self._GxwHT = (ds.Gxw / sx[:, None]).T.copy()
        self._GurH = ds.Gur / su[:, None]
        self._GuwHT = (ds.Guw / su[:, None]).T.copy()
        self._EhT = ds.scaled.E.T.copy()

    def _scale_initial_set(self) -> None:
        """mu^ = mu / (L hw_ref + offset): the aux variables' bounds are about 1."""
        ds = self._design
        init = ds.initial_set
        smu = init.L @ ds.hw_ref + init.offset
        smu = np.where(smu > 0, smu, 1.0)
        self._Gmuh = init.G * smu[None, :] / ds.sx[:, None]
        self._Lmun = init.L / smu[:, None]
        self._mu_offn = init.offset / smu

    @property
    def n_aux(self) -> int:
        """Number of auxiliary variables mu of the initial constraint."""
        return self._Gmuh.shape[1]

    def _build_constraint_matrix(self) -> None:
        """A of the QP and its row blocks (dyn, init, mu, x, u, term)."""
        ds = self._design
        N, n, m = ds.N, ds.n, ds.m
        nmu = self.n_aux
        nX, nU = n * (N + 1), m * N
        self._nX, self._nU, self._nz = nX, nU, nX + nU + nmu
        blocks = []
        self._rows: dict[str, slice] = {}

        def add(name, mat):
            start = sum(b.shape[0] for b in blocks)
            blocks.append(mat)
            self._rows[name] = slice(start, start + mat.shape[0])

        Ah, Bh = ds.scaled.A, ds.scaled.B
        Sx_next = sp.hstack([sp.csr_matrix((nX - n, n)), sp.identity(nX - n)])
        Sx_cur = sp.hstack([sp.identity(nX - n), sp.csr_matrix((nX - n, n))])
        add(  # x^_{k+1} - A^ x^_k - B^ u^_k = E^ w_bar_k
            "dyn",
            sp.hstack(
                [
                    Sx_next - sp.kron(sp.identity(N), Ah) @ Sx_cur,
                    -sp.kron(sp.identity(N), Bh),
                    sp.csr_matrix((N * n, nmu)),
                ]
            ),
        )
        I_n = sp.identity(n, format="csr")
        add("init", sp.hstack([I_n, sp.csr_matrix((n, nX - n + nU)), sp.csr_matrix(self._Gmuh)]))
        if nmu:
            add("mu", sp.hstack([sp.csr_matrix((nmu, nX + nU)), sp.identity(nmu)]))
        tg = ds.tightening
        rx, ru = tg.n_rows_x, tg.n_rows_u
        if rx:
            kron_x = sp.kron(sp.identity(N + 1), tg.F_x)
            add("x", sp.hstack([kron_x, sp.csr_matrix((rx * (N + 1), nU + nmu))]))
        if ru:
            kron_u = sp.kron(sp.identity(N), tg.F_u)
            add(
                "u",
                sp.hstack([sp.csr_matrix((ru * N, nX)), kron_u, sp.csr_matrix((ru * N, nmu))]),
            )
        self._D_term = None
        if ds.terminal_mode != "none":
            D = ds.terminal.D if ds.terminal_mode == "polytope" else np.eye(n)
            nf = D.shape[0]
            add(
                "term",
                sp.hstack(
                    [sp.csr_matrix((nf, n * N)), sp.csr_matrix(D), sp.csr_matrix((nf, nU + nmu))]
                ),
            )
            self._D_term = D
        self.A = sp.vstack(blocks, format="csc")
        self._n_rows = self.A.shape[0]

    def _build_cost_matrix(self, aux_regularisation: float) -> None:
        """P of the QP (upper triangle): 2 c blockdiag(Q^.., P^, R^.., aux I / (2 c))."""
        N = self._design.N
        c2 = 2 * self._cscale
        P = (
            sp.block_diag(
                [
                    sp.kron(sp.identity(N), self._Qh),
                    self._Ph,
                    sp.kron(sp.identity(N), self._Rh),
                    aux_regularisation * sp.identity(self.n_aux) / c2,
                ],
                format="csc",
            )
            * c2
        )
        self.P = sp.triu(P, format="csc")

    def _tabulate(self, data: StepData) -> None:
        """y0, M_y of y = y0 + M_y d by probing :meth:`_vectors` at d = 0 and d = e_j."""
        d0 = np.zeros(data.size)
        y0 = self._vectors(*data.split(d0))
        M = np.empty((y0.shape[0], data.size))
        for j in range(data.size):
            dj = d0.copy()
            dj[j] = 1.0
            M[:, j] = self._vectors(*data.split(dj)) - y0
        M[np.abs(y0) >= 0.5 * INFINITY] = 0.0  # no bound: a constant row
        M[np.abs(M) < 1e-14 * max(1.0, np.abs(M).max())] = 0.0
        self._y0, self._My = y0, M
        ds = self._design
        nr, nz = self._n_rows, self._nz
        nb = ds.terminal.h.shape[0] if ds.terminal is not None else 0
        sizes = (
            ("l", nr),
            ("u", nr),
            ("q", nz),
            ("b", nb),
            ("zref", self._nX + self._nU),
            ("mx", ds.tightening.n_rows_x),
            ("mu", ds.tightening.n_rows_u),
        )
        ys, start = {}, 0
        for name, size in sizes:
            ys[name] = slice(start, start + size)
            start += size
        if ds.terminal is not None:
            t = self._rows["term"]
            ys["term_u"] = slice(ys["u"].start + t.start, ys["u"].start + t.stop)
        self._ys = ys

    def _condense(self) -> None:
        """Replace the sparse layout of y by the condensed one (condensing.py): the
        solver's vectors (q, l, u) are f and the condensed bounds; s = z at v = 0 and the
        sparse q_z are kept for the plan and the objective. Composed with y0 and every
        column of M_y once, so a step is still one mat-vec."""
        ys, y0 = self._ys, self._y0
        Y = np.column_stack([y0, self._My])
        never = (np.abs(y0[ys["l"]]) >= 0.5 * INFINITY) & (np.abs(y0[ys["u"]]) >= 0.5 * INFINITY)
        c = Condensing(self.P, self.A, self._rows, self._nX, self.n_aux, never)
        f, lo, up, s = c.vectors(Y[ys["q"]], Y[ys["l"]], Y[ys["u"]])
        inf_lo, inf_up = c.infinite_bounds(y0[ys["l"]], y0[ys["u"]], INFINITY)
        for bounds, infinite, sign in ((lo, inf_lo, -1.0), (up, inf_up, 1.0)):
            bounds[infinite] = 0.0
            bounds[infinite, 0] = sign * INFINITY
        pieces = [("q", f), ("l", lo), ("u", up), ("s", s), ("q_z", Y[ys["q"]])]
        pieces += [(name, Y[ys[name]]) for name in ("b", "zref", "mx", "mu")]
        layout, start = {}, 0
        for name, block in pieces:
            layout[name] = slice(start, start + block.shape[0])
            start += block.shape[0]
        if "term_u" in ys:
            t = c.row_positions(self._rows["term"])
            layout["term_u"] = slice(layout["u"].start + t[0], layout["u"].start + t[-1] + 1)
        Y = np.vstack([block for _, block in pieces])
        self._y0, self._My, self._ys = Y[:, 0].copy(), Y[:, 1:], layout
        self.condensing = c

    def _make_solver(self, options: TubeMPCOptions):
        """The solver of the formulation, set up with the vectors of d = 0."""
        y0, ys = self._y0, self._ys
        lower = np.minimum(y0[ys["l"]], y0[ys["u"]])
        upper = np.maximum(y0[ys["l"]], y0[ys["u"]])
        prim_res_ok = 0.25 * self._design.tightening.backoff
        c = self.condensing
        if c is None:
            return OSQPSolver(
                self.P, y0[ys["q"]].copy(), self.A, lower, upper, options, prim_res_ok
            )
        if options.solver == "daqp":
            return DAQPSolver(c.H, y0[ys["q"]], c.A, lower, upper, c.n_aux, options)
        A = sp.vstack([sp.eye(c.n_aux, c.n_v), sp.csr_matrix(c.A)], format="csc")
        P = sp.triu(sp.csc_matrix(c.H), format="csc")
        return OSQPSolver(P, y0[ys["q"]].copy(), A, lower, upper, options, prim_res_ok)

    # ------------------------------------------------------------------ per-step data
    def _vectors(self, x, r, W, h1, h2) -> np.ndarray:
        """y = [l; u; q; b; z_ref; margins_x; margins_u] for the data, without theta.

        The readable definition of the per-step QP data; :meth:`_tabulate` turns it into
        y0 + M_y d. b: the terminal slack b(t); z_ref: [x^_r,0..x^_r,N, u^_r,0..u^_r,N-1].
        """
        ds = self._design
        N, n = ds.N, ds.n
        tg, rows = ds.tightening, self._rows
        hw = np.concatenate([h1, h2])  # [W_1 half-widths; L2]
        lo = np.zeros(self._n_rows)
        up = np.zeros(self._n_rows)
        qv = np.zeros(self._nz)
        mx = tg.M_x @ hw
        mu = tg.M_u @ hw
        # steady-state references (scaled): x_r,k, u_r,k from r and w_bar_k (k = N: w_bar_{N-1})
        Xr = np.empty((N + 1, n))
        Xr[:N] = W @ self._GxwHT + self._GxrH @ r
        Xr[N] = Xr[N - 1]
        Ur = W @ self._GuwHT + self._GurH @ r
        dyn = (W @ self._EhT).ravel()
        lo[rows["dyn"]] = dyn
        up[rows["dyn"]] = dyn
        xh = x / ds.sx
        if ds.initial_set.mode == "measured":  # x~_0 = x_t
            lo[rows["init"]] = xh
            up[rows["init"]] = xh
        else:
            rhs = xh - ds.c_S / ds.sx
            lo[rows["init"]] = rhs
            up[rows["init"]] = rhs
            if self.n_aux:
                bm = self._Lmun @ hw + self._mu_offn
                lo[rows["mu"]] = -bm
                up[rows["mu"]] = bm
        if tg.n_rows_x:
            ub = np.tile(tg.hi_x - mx, N + 1)
            lb = np.tile(tg.lo_x + mx, N + 1)
            if ds.initial_set.mode == "measured":  # X-bar at k = 0 constrains no decision
                ub[: tg.n_rows_x] = np.inf
                lb[: tg.n_rows_x] = -np.inf
            up[rows["x"]] = ub
            lo[rows["x"]] = lb
        if tg.n_rows_u:
            up[rows["u"]] = np.tile(tg.hi_u - mu, N)
            lo[rows["u"]] = np.tile(tg.lo_u + mu, N)
        b = np.zeros(0)
        if ds.terminal is not None:
            b = ds.terminal_slack(Xr[N], Ur[N - 1], hw)
            up[rows["term"]] = self._D_term @ Xr[N]  # + theta, added by update()
            lo[rows["term"]] = -np.inf
        elif self._D_term is not None:  # x~_N = x_r,N
            up[rows["term"]] = Xr[N]
            lo[rows["term"]] = Xr[N]
        np.clip(lo, -INFINITY, INFINITY, out=lo)
        np.clip(up, -INFINITY, INFINITY, out=up)
        Xc, Uc = (Xr, Ur) if self._trajectory is None else self._trajectory(Xr, Ur, W)
        qx = np.vstack([Xc[:N] @ self._Qq, Xr[N] @ self._Pq])
        qu = np.zeros_like(Ur) if self._paper_cost else Uc @ self._Rq
        qv[: self._nX] = qx.ravel()
        qv[self._nX : self._nX + self._nU] = qu.ravel()
        zref = np.concatenate([Xr.ravel(), Ur.ravel()])
        margins = (tg.margin_map_x @ hw, tg.margin_map_u @ hw)
        return np.concatenate([lo, up, qv, b, zref, *margins])

    def sparse_vectors(self, x, r, W, h1, h2):
        """(q, l, u, theta) of the sparse QP (P, A) for validated data, readable path."""
        y = self._vectors(x, r, W, h1, h2)
        rows, n_rows = self._rows, self._n_rows
        q, lo, up = y[2 * n_rows : 2 * n_rows + self._nz], y[:n_rows], y[n_rows : 2 * n_rows]
        theta = math.nan
        if self._design.terminal is not None:
            nb = self._design.terminal.h.shape[0]
            b = y[2 * n_rows + self._nz : 2 * n_rows + self._nz + nb]
            theta = self._design.terminal.theta(b)
            up[rows["term"]] += theta
        return q, lo, up, theta

    def vectors(self, x, r, W, h1, h2):
        """(q, l, u, theta) of the solver's QP (sparse or condensed) for validated data,
        by the readable path: the condensing applied to :meth:`sparse_vectors`."""
        q, lo, up, theta = self.sparse_vectors(x, r, W, h1, h2)
        c = self.condensing
        if c is not None:
            inf_lo, inf_up = c.infinite_bounds(lo, up, INFINITY)
            q, lo, up, _ = c.vectors(q, lo, up)
            lo[inf_lo], up[inf_up] = -INFINITY, INFINITY
        return q, lo, up, theta

    def update(self, d: np.ndarray) -> None:
        """Re-tighten for the step data d: y = y0 + M_y d, then theta (one mat-vec).

        y is a new vector every step: a solution keeps views of it (its references)."""
        y = self._My @ d
        y += self._y0
        theta = math.nan
        if self._inv_h is not None:
            theta = float((y[self._b_rows] * self._inv_h).min())
            theta = theta if theta > 0.0 else 0.0
            y[self._term_upper] += theta
        self._y, self.theta = y, theta

    def current_vectors(self):
        """(q, l, u, theta) of the last :meth:`update`."""
        ys = self._ys
        return self._y[ys["q"]], self._y[ys["l"]], self._y[ys["u"]], self.theta

    def margins(self):
        """(margins_x, margins_u) of the last update: h_S(F_i), h_S(K^T G_i) (original
        units; rows are further shifted by F c_S for a non-centred W)."""
        return self._y[self._ys["mx"]], self._y[self._ys["mu"]]

    def stage_reference(self):
        """(x_r,0, u_r,0) of the last update in original units."""
        ds, zref = self._design, self._y[self._ys["zref"]]
        return zref[: ds.n] * ds.sx, zref[self._nX : self._nX + ds.m] * ds.su

    # ------------------------------------------------------------------ solve
    def solve(self) -> QPSolution:
        """Solve with the vectors of the last update (and apply a forced failure).
        ``qp_time_us`` is the wall time of the call into the solver: the solvers' own
        solve times leave out their data update (DAQP's forms the LDP, R^-T f and the
        bound shifts, O(n^2): on the shipped 148-variable QP more than the solve)."""
        y, ys = self._y, self._ys
        t0 = time.perf_counter()
        res = self.solver.solve(y[ys["q"]], y[ys["l"]], y[ys["u"]])
        call_us = (time.perf_counter() - t0) * 1e6
        accepted, status, v, forced = res.accepted, res.status, res.z, None
        c = self.condensing
        s = None if c is None else y[ys["s"]]
        cost_terms = (res.objective, s, y[ys["q_z" if c is not None else "q"]], self._cscale)
        if self._forced:
            forced = self._forced.pop(0)
            status = f"forced:{forced}"
            if forced == "non_finite":
                v = np.full(v.shape[0], np.nan)
            else:
                accepted = False
        x0 = u0 = None
        if accepted:
            ds = self._design
            first = self._first_rows_of_z(v, s)
            x0 = first[: ds.n] * ds.sx
            u0 = first[ds.n :] * ds.su
        return QPSolution(
            accepted=accepted,
            status=status,
            forced=forced,
            iterations=res.iterations,
            qp_time_us=call_us,
            x_nom_0=x0,
            u_nom_0=u0,
            v=v,
            condensing=c,
            zref=y[ys["zref"]],
            layout=self.layout,
            cost_terms=cost_terms,
        )

    def _first_rows_of_z(self, v, s) -> np.ndarray:
        """[x~^_0; u~^_0] of the solution: the rows of z = T v + s a step applies, without
        the rest of z (the same sums row by row as the full product)."""
        if s is None:
            return v[self._first_rows]
        first = self._T_first @ v
        first += s[self._first_rows]
        return first

    def warm_start(self, X, U) -> None:
        """Start the next solve from the plan (X, U) (original units)."""
        z = self.layout.scale(X, U)
        c = self.condensing
        self.solver.warm_start(z if c is None else c.free_variables(z))

    def cold_start(self) -> None:
        """The next solve has no usable warm start (more iterations allowed)."""
        self.solver.cold_start()

    def force_failure(self, kind: str, times: int = 1) -> None:
        """Make the next ``times`` solves fail (tests of the fallbacks).

        kind: 'infeasible' (not accepted, as if primal infeasible), 'max_iter' (not
        accepted, as if stopped at max_iter), 'non_finite' (solution replaced by NaN),
        'no_candidate' (not accepted; the caller also drops the stored plan).
        """
        if kind not in FORCEABLE:
            raise ValueError(f"kind must be one of {FORCEABLE}, got {kind!r}")
        self._forced.extend([kind] * int(times))

    @property
    def size(self):
        """(variables, constraint rows, nnz(P), nnz(A))."""
        return self._nz, self._n_rows, self.P.nnz, self.A.nnz
