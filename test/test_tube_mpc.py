"""TubeMPC on textbook systems: QP vs independent solve, closed loop, fallbacks, API."""

import numpy as np
import pytest
from scipy.optimize import minimize

from lrmpc_ros.tube import (
    Box,
    BoxDisturbance,
    Constraints,
    LTIModel,
    Polytope,
    StepStatus,
    TubeMPC,
    TubeMPCOptions,
    lqr,
)
from lrmpc_ros.tube.step_data import StepData

# Mayne, Seron, Rakovic (2005) / Rawlings-Mayne-Diehl double integrator
A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.5], [1.0]])
MODEL = LTIModel(A, B, np.eye(2), np.array([[1.0, 0.0]]))
X_SET = Box([-np.inf, -np.inf], [np.inf, 2.0])
U_SET = Box([-1.0], [1.0])
W = BoxDisturbance([0.1, 0.1])
Q, R = np.eye(2), np.array([[0.01]])
X0 = np.array([-5.0, -2.0])


def _ctrl(**opts):
    return TubeMPC(
        MODEL, Constraints(X_SET, U_SET), W, N=9, Q=Q, R=R, options=TubeMPCOptions(**opts)
    )


def _independent_qp(ctrl: TubeMPC, x, r, wbar):
    """Eq. (OptimFinal) from scratch in original units, solved by SLSQP.

    Tightening from a fresh zonotope S (support function), inner initial set
    c_S + W, terminal set theta O from the controller's O (design) with theta recomputed.
    """
    n, m, N = 2, 1, ctrl.design.N
    hw = np.array([0.1, 0.1, 0.0, 0.0])
    S = ctrl.mrpi.zonotope(hw)
    xr, ur = ctrl.steady_state(r, wbar)
    # tightened bounds: x2 <= 2 - h_S(e2); |u| <= 1 - h_S(K^T)
    hx = 2.0 - S.support(np.array([0.0, 1.0]))[0]
    hu = 1.0 - S.support(ctrl.K)[0]
    # terminal set in scaled coordinates: D (x_N - x_r)/sx <= theta
    D = ctrl.terminal.D
    sx, su = ctrl.design.sx, ctrl.design.su
    H = ctrl.terminal.H  # rows: x2 (upper), K (upper), -K (lower), scaled
    b = np.array(
        [hx / sx[1] - xr[1] / sx[1], hu / su[0] - ur[0] / su[0], hu / su[0] + ur[0] / su[0]]
    )
    assert H.shape[0] == 3
    theta = max(0.0, np.min(b / ctrl.terminal.h))
    P = ctrl.P
    nx, nu = n * (N + 1), m * N

    def split(z):
        return z[:nx].reshape(N + 1, n), z[nx : nx + nu].reshape(N, m), z[nx + nu :]

    def cost(z):
        X, U, _ = split(z)
        dx, du = X - xr, U - ur
        return float(
            np.einsum("ki,ij,kj->", dx[:N], Q, dx[:N])
            + np.einsum("ki,ij,kj->", du, R, du)
            + dx[N] @ P @ dx[N]
        )

    def eqs(z):
        X, U, mu = split(z)
        dyn = (X[1:] - X[:N] @ A.T - U @ B.T - wbar).ravel()
        init = x - X[0] - mu  # x_t - x~_0 = G0 mu, G0 = I (E = I), |mu| <= 0.1
        return np.concatenate([dyn, init])

    def ineqs(z):
        X, U, mu = split(z)
        return np.concatenate(
            [
                hx - X[:, 1],
                hu - U[:, 0],
                hu + U[:, 0],
                0.1 - mu,
                0.1 + mu,
                theta - D @ ((X[N] - xr) / sx),
            ]
        )

    nzv = nx + nu + 2
    # the constraints are affine and the cost quadratic: exact derivatives by probing
    eye = np.eye(nzv)
    Jeq = np.array([eqs(e) - eqs(np.zeros(nzv)) for e in eye]).T
    Jin = np.array([ineqs(e) - ineqs(np.zeros(nzv)) for e in eye]).T
    c0 = cost(np.zeros(nzv))
    g = np.array([(cost(e) - cost(-e)) / 2 for e in eye])
    Hd = np.array([[cost(ei + ej) for ej in eye] for ei in eye])
    Hs = (
        Hd
        - np.array([cost(e) for e in eye])[:, None]
        - np.array([cost(e) for e in eye])[None, :]
        + c0
    )
    z0 = np.zeros(nzv)
    z0[:nx] = np.tile(x, N + 1)
    res = minimize(
        cost,
        z0,
        jac=lambda z: Hs @ z + g,
        method="SLSQP",
        constraints=[
            {"type": "eq", "fun": eqs, "jac": lambda z: Jeq},
            {"type": "ineq", "fun": ineqs, "jac": lambda z: Jin},
        ],
        options={"maxiter": 2000, "ftol": 1e-13},
    )
    assert res.success, res.message
    X, U, _ = split(res.x)
    return X[0], U[0], res.fun


@pytest.mark.parametrize("x", [X0, np.array([-2.0, 1.5]), np.array([0.3, -0.2])])
def test_qp_solution_equals_independent_solve(x):
    ctrl = _ctrl(backoff=0.0, eps_abs=1e-7, eps_rel=1e-7, max_iter=20000, aux_regularisation=0.0)
    r = np.zeros(1)
    res = ctrl.make_step(x, r)
    assert res.status == StepStatus.OPTIMAL
    x0, u0, J = _independent_qp(ctrl, x, r, np.zeros(2))
    np.testing.assert_allclose(res.x_nom_0, x0, atol=2e-4)
    np.testing.assert_allclose(res.u_nom_0, u0, atol=2e-4)
    assert res.objective == pytest.approx(J, rel=1e-4, abs=1e-6)
    # default accuracy (eps 1e-5) is within 1e-3 of the exact optimum on the input
    ctrl_default = _ctrl()
    res_d = ctrl_default.make_step(x, r)
    assert abs(res_d.u_nom_0[0] - u0[0]) < 1e-3


@pytest.mark.parametrize("stage_reference", ["steady", "trajectory"])
@pytest.mark.parametrize(
    "solver, formulation", [("daqp", "condensed"), ("osqp", "condensed"), ("osqp", "sparse")]
)
def test_fast_path_equals_reference_vectors(solver, formulation, stage_reference):
    """The tabulated y = y0 + M_y d (and theta) equals the readable definition, with the
    condensing folded into the map as much as without."""
    ctrl = _ctrl(solver=solver, formulation=formulation, stage_reference=stage_reference)
    data = StepData(2, 1, 2, 9, ctrl.design.hw_ref)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, r = rng.normal(size=2), rng.normal(size=1) * 0.1
        wbar = rng.normal(size=(9, 2)) * 0.01
        h1 = rng.uniform(0.0, 0.2, 2)
        h2 = rng.uniform(0.0, 1.0) * ctrl.design.hw_ref[2:]  # a learned L2
        q_ref, l_ref, u_ref, th_ref = ctrl.qp_vectors(x, r, wbar, h1, h2)
        data.load(x, r, wbar, h1, h2)
        ctrl.qp.update(data.d)
        q, lo, up, th = ctrl.qp.current_vectors()
        np.testing.assert_allclose(q, q_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(lo, l_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(up, u_ref, rtol=1e-12, atol=1e-12)
        assert th == pytest.approx(th_ref, rel=1e-12) and th > 0


def test_controller_margins_equal_support_from_scratch_for_learned_halfwidths():
    ctrl = _ctrl()
    rng = np.random.default_rng(1)
    for _ in range(5):
        h1 = rng.uniform(0.0, 0.3, 2)
        res = ctrl.make_step(np.zeros(2), np.zeros(1), None, h1)
        S = ctrl.mrpi.zonotope(np.concatenate([h1, [0.0, 0.0]]))
        np.testing.assert_allclose(res.margins_x, S.support(np.array([[0.0, 1.0]])), rtol=1e-12)
        np.testing.assert_allclose(res.margins_u, S.support(ctrl.K), rtol=1e-12)
        mx, mu = ctrl.design.margins(h1)  # the design's map, without the QP
        np.testing.assert_allclose(mx, res.margins_x, rtol=1e-12)
        np.testing.assert_allclose(mu, res.margins_u, rtol=1e-12)


def _run(ctrl, x0, steps, rng, mode, r=None, h1=None, w_fn=None):
    x = x0.copy()
    viol_x = viol_u = 0
    r = np.zeros(1) if r is None else r
    for k in range(steps):
        res = ctrl.make_step(x, r, None, h1)
        u = res.u
        assert np.isfinite(u).all()
        viol_u += int(abs(u[0]) > 1.0)
        if w_fn is not None:
            w = w_fn(k)
        elif mode == "vertex":
            w = rng.choice([-0.1, 0.1], 2)
        elif mode == "push":  # drive x2 towards its bound
            w = np.array([0.1, 0.1]) if x[1] < 1.8 else rng.choice([-0.1, 0.1], 2)
        else:
            w = rng.uniform(-0.1, 0.1, 2)
        x = A @ x + B @ u + w
        viol_x += int(x[1] > 2.0)
    return viol_x, viol_u, x


@pytest.mark.parametrize("initial", ["inner", "rpi", "measured"])
def test_monte_carlo_closed_loop_keeps_true_constraints(initial):
    rng = np.random.default_rng(2)
    total_x = total_u = fallbacks = 0
    for trial in range(8):
        ctrl = _ctrl(initial_constraint=initial)
        mode = ("uniform", "vertex", "push")[trial % 3]
        x0 = X0 if trial < 4 else rng.uniform([-6.0, -2.5], [1.0, 1.9])
        vx, vu, x = _run(ctrl, x0, 30, rng, mode)
        total_x += vx
        total_u += vu
        fallbacks += ctrl.fallback_count
        assert np.abs(x).max() < 1.0  # converged into the tube around 0
    assert total_x == 0 and total_u == 0
    if initial == "rpi":  # Omega_0 = S is RPI: QP always feasible
        assert fallbacks == 0
    else:  # the Theorem 1 candidate covers the rest
        assert fallbacks <= 8


@pytest.mark.parametrize("mode", ["vertex", "push"])
def test_recursive_feasibility_long_run(mode):
    """Omega_0 = S (RPI): the shifted plan is feasible, so the QP never fails (Theorem 1)."""
    ctrl = _ctrl(initial_constraint="rpi")
    rng = np.random.default_rng(3)
    vx, vu, _ = _run(ctrl, X0, 600, rng, mode)  # disturbances at the vertices of W
    assert (vx, vu) == (0, 0)
    assert ctrl.fallback_count == 0
    assert ctrl.status_counts["optimal"] == 600


def test_inner_initial_set_long_run_is_safe_with_candidate():
    """Omega_0 = c_S + W (default, cheap) is not RPI: near the bound the QP can be
    infeasible, the Theorem 1 candidate is applied, and the true constraints still hold."""
    ctrl = _ctrl()
    rng = np.random.default_rng(3)
    vx, vu, _ = _run(ctrl, X0, 600, rng, "push")
    assert (vx, vu) == (0, 0)
    assert ctrl.status_counts["ancillary"] == 0
    assert ctrl.status_counts["optimal"] >= 590


def test_lrmpc_time_varying_halfwidths_keep_constraints():
    """W-hat changes every step; the true disturbance stays inside the current W-hat."""
    ctrl = _ctrl()
    rng = np.random.default_rng(4)
    x = X0.copy()
    viol = 0
    margins = []
    for k in range(200):
        h1 = np.full(2, 0.02 + 0.08 * (0.5 + 0.5 * np.sin(0.05 * k)))
        res = ctrl.make_step(x, np.zeros(1), None, h1)
        margins.append(res.margins_u[0])
        w = rng.choice([-1.0, 1.0], 2) * h1
        x = A @ x + B @ res.u + w
        viol += int(x[1] > 2.0) + int(abs(res.u[0]) > 1.0)
    assert viol == 0
    # a shrinking W-hat can make the previous tube too large for the new initial set: the
    # Theorem 1 candidate (planned with the old, larger set) is then used, never the
    # ancillary law
    assert ctrl.status_counts["ancillary"] == 0
    assert ctrl.status_counts["optimal"] >= 190
    assert max(margins) > 2 * min(margins)  # the tube really changes


def test_forced_failures_exercise_each_fallback():
    ctrl = _ctrl()
    # no plan yet: forced failure at the first step -> ancillary (saturated terminal law)
    ctrl.force_failure("infeasible")
    res = ctrl.make_step(X0, np.zeros(1))
    assert res.status == StepStatus.ANCILLARY and res.solver_status == "forced:infeasible"
    xr, ur = ctrl.steady_state(np.zeros(1))
    assert res.u[0] == pytest.approx(np.clip(ur + ctrl.K @ (X0 - xr), -1, 1)[0])
    x = A @ X0 + B @ res.u
    prev = ctrl.make_step(x, np.zeros(1))  # optimal, plan stored
    assert prev.status == StepStatus.OPTIMAL
    plan_X, plan_U = ctrl.stored_plan()[:2]
    x = A @ x + B @ prev.u + np.array([0.05, -0.05])
    for kind in ("infeasible", "max_iter", "non_finite"):
        ctrl.force_failure(kind)
        res = ctrl.make_step(x, np.zeros(1))
        assert res.status == StepStatus.CANDIDATE, kind
        assert res.solver_status == f"forced:{kind}"
        assert np.isfinite(res.u).all() and np.isnan(res.objective)
        if kind == "infeasible":  # Theorem 1: x~_1|t, u~_1|t + feedback
            np.testing.assert_allclose(res.x_nom_0, plan_X[1])
            np.testing.assert_allclose(res.u, np.clip(plan_U[1] + ctrl.K @ (x - plan_X[1]), -1, 1))
        x = A @ x + B @ res.u
    ctrl.force_failure("no_candidate")
    res = ctrl.make_step(x, np.zeros(1))
    assert res.status == StepStatus.ANCILLARY
    assert ctrl.fallback_count == 5
    assert ctrl.status_counts == {"optimal": 1, "candidate": 3, "ancillary": 2}
    with pytest.raises(ValueError, match="kind"):
        ctrl.force_failure("nonsense")


def test_candidate_rejected_when_state_leaves_the_tube_and_real_infeasibility():
    ctrl = _ctrl()
    res = ctrl.make_step(X0, np.zeros(1))
    assert res.status == StepStatus.OPTIMAL
    x_far = A @ X0 + B @ res.u + np.array([3.0, 0.0])  # disturbance far outside W
    ctrl.force_failure("infeasible")
    res = ctrl.make_step(x_far, np.zeros(1))
    assert res.status == StepStatus.ANCILLARY
    # genuinely infeasible state (x2 far above its bound): OSQP fails, output finite and in U
    res = ctrl.make_step(np.array([0.0, 2.5]), np.zeros(1))
    res = ctrl.make_step(np.array([0.0, 6.0]), np.zeros(1))
    assert res.status != StepStatus.OPTIMAL
    assert np.isfinite(res.u).all() and abs(res.u[0]) <= 1.0


def test_many_consecutive_candidates_stay_safe():
    ctrl = _ctrl()
    rng = np.random.default_rng(5)
    x = X0.copy()
    for _ in range(3):
        res = ctrl.make_step(x, np.zeros(1))
        x = A @ x + B @ res.u + rng.uniform(-0.1, 0.1, 2)
    ctrl.force_failure("infeasible", times=25)  # far beyond the horizon N = 9
    for _ in range(25):
        res = ctrl.make_step(x, np.zeros(1))
        assert res.status == StepStatus.CANDIDATE
        assert abs(res.u[0]) <= 1.0
        x = A @ x + B @ res.u + rng.choice([-0.1, 0.1], 2)
        assert x[1] <= 2.0
    assert np.abs(x).max() < 1.0


def test_plain_mpc_is_lqr_near_the_reference():
    ctrl = _ctrl(tube=False)
    res_lqr = lqr(A, B, Q, R)
    for x in (np.array([0.05, -0.02]), np.array([-0.2, 0.1])):
        res = ctrl.make_step(x, np.array([0.1]))
        xr, ur = ctrl.steady_state(np.array([0.1]))
        assert res.status == StepStatus.OPTIMAL
        np.testing.assert_allclose(res.u, ur + res_lqr.K @ (x - xr), atol=2e-4)
        assert res.margins_x.tolist() == [0.0] and res.margins_u.tolist() == [0.0]
        np.testing.assert_allclose(res.x_nom_0, x, atol=1e-4)  # x~_0 = x_t without a tube
    # with a disturbance-free model the nominal MPC keeps the constraints from X0
    vx, vu, x = _run(ctrl, X0, 40, np.random.default_rng(0), "uniform", w_fn=lambda k: np.zeros(2))
    assert (vx, vu) == (0, 0) and np.abs(x).max() < 1e-3


def test_polytope_constraints_and_paper_cost_option():
    octagon = np.array([[np.cos(a), np.sin(a)] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    Xp = Polytope(np.vstack([[0.0, 1.0], [-1.0, 0.0]]), [2.0, 8.0])
    Up = Polytope(np.array([[1.0], [-1.0]]), [1.0, 1.0])
    ctrl = TubeMPC(
        MODEL,
        Constraints(Xp, Up),
        W,
        N=9,
        Q=Q,
        R=R,
        options=TubeMPCOptions(initial_constraint="rpi"),
    )
    vx, vu, x = _run(ctrl, X0, 40, np.random.default_rng(6), "vertex")
    assert (vx, vu) == (0, 0) and ctrl.fallback_count == 0
    # a 2-input system with an octagonal input set: ancillary saturation stays inside
    A2 = np.array([[0.9, 0.3], [-0.2, 0.95]])
    m2 = LTIModel(A2, np.eye(2), np.eye(2), np.eye(2))
    Uo = Polytope(octagon, np.ones(8))
    c2 = TubeMPC(
        m2,
        Constraints(Box([-5, -5], [5, 5]), Uo),
        BoxDisturbance([0.02, 0.02]),
        N=5,
        Q=np.eye(2),
        R=np.eye(2),
        options=TubeMPCOptions(cost="paper"),
    )
    c2.force_failure("no_candidate")
    res = c2.make_step(np.array([4.0, -4.0]), np.array([1.0, 0.5]))
    assert res.status == StepStatus.ANCILLARY
    assert (octagon @ res.u <= 1.0 + 1e-12).all()
    # paper cost (||u~||_R) leaves an offset, the offset-free cost does not
    x = np.zeros(2)
    for _ in range(60):
        x = A2 @ x + c2.make_step(x, np.array([1.0, 0.5])).u
    c3 = TubeMPC(
        m2,
        Constraints(Box([-5, -5], [5, 5]), Uo),
        BoxDisturbance([0.02, 0.02]),
        N=5,
        Q=np.eye(2),
        R=np.eye(2),
    )
    x3 = np.zeros(2)
    for _ in range(60):
        x3 = A2 @ x3 + c3.make_step(x3, np.array([1.0, 0.5])).u
    assert np.abs(x - [1.0, 0.5]).max() > 0.02
    assert np.abs(x3 - [1.0, 0.5]).max() < 1e-3


def test_validation_errors_name_the_argument():
    ctrl = _ctrl()
    with pytest.raises(ValueError, match="x_t"):
        ctrl.make_step(np.zeros(3), np.zeros(1))
    with pytest.raises(ValueError, match="x_t"):
        ctrl.make_step(np.array([np.nan, 0.0]), np.zeros(1))
    with pytest.raises(ValueError, match="r "):
        ctrl.make_step(np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="w_mean_seq"):
        ctrl.make_step(np.zeros(2), np.zeros(1), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="w_mean_seq"):
        ctrl.make_step(np.zeros(2), np.zeros(1), np.full(2, np.inf))
    with pytest.raises(ValueError, match="w1_halfwidths"):
        ctrl.make_step(np.zeros(2), np.zeros(1), None, np.array([-0.1, 0.1]))
    with pytest.raises(ValueError, match="w1_halfwidths"):
        ctrl.make_step(np.zeros(2), np.zeros(1), None, np.array([np.nan, 0.1]))
    with pytest.raises(ValueError, match="N"):
        TubeMPC(MODEL, Constraints(X_SET, U_SET), W, N=0, Q=Q, R=R)
    with pytest.raises(ValueError, match="Q"):
        TubeMPC(MODEL, Constraints(X_SET, U_SET), W, N=3, Q=np.eye(3), R=R)
    with pytest.raises(ValueError, match="initial_constraint"):
        _ctrl(initial_constraint="free")
    with pytest.raises(ValueError, match="tightened constraint set is empty|design point"):
        TubeMPC(MODEL, Constraints(X_SET, U_SET), BoxDisturbance([2.0, 2.0]), N=3, Q=Q, R=R)
    with pytest.raises(ValueError, match="model.C"):
        TubeMPC({"A": A, "B": B, "E": np.eye(2)}, Constraints(X_SET, U_SET), W, N=3, Q=Q, R=R)
    # nothing was applied by the rejected calls
    assert sum(ctrl.status_counts.values()) == 0


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_public_osqp_api_path_gives_the_same_result(formulation):
    fast = _ctrl(solver="osqp", formulation=formulation)
    slow = _ctrl(solver="osqp", formulation=formulation, fast_api=False)
    assert fast.qp.solver.uses_fast_api and not slow.qp.solver.uses_fast_api
    rng = np.random.default_rng(7)
    x = X0.copy()
    for _ in range(15):
        a, b = fast.make_step(x, np.zeros(1)), slow.make_step(x, np.zeros(1))
        np.testing.assert_allclose(a.u, b.u, rtol=1e-12, atol=1e-12)
        assert a.iterations == b.iterations and a.status == b.status
        x = A @ x + B @ a.u + rng.uniform(-0.1, 0.1, 2)


def test_non_centred_W_shifts_the_tube_and_keeps_constraints():
    dist = BoxDisturbance([0.05, 0.05], w1_centre=[0.03, 0.04])
    ctrl = TubeMPC(MODEL, Constraints(X_SET, U_SET), dist, N=9, Q=Q, R=R)
    c_S = np.linalg.solve(np.eye(2) - ctrl.A_K, [0.03, 0.04])
    np.testing.assert_allclose(ctrl.design.c_S, c_S)
    rng = np.random.default_rng(8)
    x, viol = X0.copy(), 0
    for _ in range(80):
        res = ctrl.make_step(x, np.zeros(1))
        x = A @ x + B @ res.u + np.array([0.03, 0.04]) + rng.choice([-0.05, 0.05], 2)
        viol += int(x[1] > 2.0) + int(abs(res.u[0]) > 1.0)
    assert viol == 0 and ctrl.status_counts["ancillary"] == 0
    with pytest.raises(ValueError, match="centred"):
        TubeMPC(
            MODEL,
            Constraints(X_SET, U_SET),
            dist,
            N=9,
            Q=Q,
            R=R,
            options=TubeMPCOptions(initial_constraint="measured"),
        )


@pytest.mark.parametrize(
    "solver, formulation", [("daqp", "condensed"), ("osqp", "condensed"), ("osqp", "sparse")]
)
def test_applied_plan_start_is_the_first_rows_of_the_full_plan(solver, formulation):
    """x~*_0, u~*_0 of a step (computed from only the rows of z = T v + s they need) are
    bit for bit the first state and input of the whole plan z (the full product), and
    the stored plan of the fallbacks is that plan in original units."""
    ctrl = _ctrl(solver=solver, formulation=formulation)
    rng = np.random.default_rng(3)
    x = X0.copy()
    for _ in range(8):
        res = ctrl.make_step(x, np.zeros(1))
        assert res.status == StepStatus.OPTIMAL
        sol = res.solution
        z = sol.z
        if sol.condensing is not None:  # the whole product, independently of the solver path
            z_full = sol.condensing.T @ sol.v + sol.cost_terms[1]
            np.testing.assert_array_equal(z, z_full)
        sx, su = ctrl.design.sx, ctrl.design.su
        nX = 2 * (ctrl.design.N + 1)
        np.testing.assert_array_equal(res.x_nom_0, z[:2] * sx)
        np.testing.assert_array_equal(res.u_nom_0, z[nX : nX + 1] * su)
        X, U, *_ = ctrl.stored_plan()
        np.testing.assert_array_equal(X[0], res.x_nom_0)
        np.testing.assert_array_equal(U[0], res.u_nom_0)
        x = A @ x + B @ res.u + rng.uniform(-0.1, 0.1, 2)


def test_step_data_halfwidths_view_follows_the_loaded_data():
    data = StepData(2, 1, 2, 9, np.array([0.1, 0.1, 0.3, 0.0]))
    data.load(X0, np.zeros(1), None, [0.05, 0.07], [0.2, 0.0])
    np.testing.assert_array_equal(data.hw, [0.05, 0.07, 0.2, 0.0])
    data.load(X0, np.zeros(1))  # the design values
    np.testing.assert_array_equal(data.hw, [0.1, 0.1, 0.3, 0.0])
    with pytest.raises(ValueError, match="w2_halfwidths must be 0 where the design L2 is 0"):
        data.load(X0, np.zeros(1), None, None, [0.2, 1e-9])
    with pytest.raises(ValueError, match="w2_halfwidths must be >= 0 and not NaN"):
        data.load(X0, np.zeros(1), None, None, [np.nan, 0.0])
