"""The QP solvers against a high-accuracy solution of the sparse QP by another solver.

Reference: test/reference/qp_reference.py (Clarabel, interior point, tolerances 1e-12, on
the sparse QP: neither the condensing nor DAQP nor OSQP is involved). The QPs: every step
of an actual in-process single-dg-harmonic lrmpc run (captured d), random perturbations
of them, random generic systems in every initial / terminal mode, and the
double integrator of Mayne et al. (2005) with a large state box.
"""

from __future__ import annotations

import dataclasses
import time

import daqp
import numpy as np
import pytest
import scipy.sparse as sp
from reference.qp_reference import NotSolved, exact_solution

from lrmpc_ros.apps.orchestrator.settings import build_dg_stack, default_settings
from lrmpc_ros.control.base import ControllerInput
from lrmpc_ros.tube import Box, BoxDisturbance, Constraints, LTIModel, TubeMPC, TubeMPCOptions
from lrmpc_ros.tube.daqp_solver import DAQPSolver
from lrmpc_ros.tube.qp import TubeQP
from lrmpc_ros.tube.step_data import StepData
from plant_sim_node.scenario import load_scenario
from plant_sim_node.simulator import make_simulator

SOLVERS = {
    "daqp": {"solver": "daqp", "formulation": "condensed"},
    "osqp condensed": {"solver": "osqp", "formulation": "condensed"},
    "osqp sparse": {"solver": "osqp", "formulation": "sparse"},
}


@pytest.fixture(scope="module")
def captured():
    """(TubeMPC, D): the step data of every step of single-dg-harmonic under lrmpc."""
    sc = load_scenario("single-dg-harmonic")
    sim = make_simulator(sc, seed=0)
    dg = sim.dg_names[0]
    settings = default_settings([dg], "lrmpc")[dg]
    settings["gp_estimator"]["refit_mode"] = "sync"
    st = build_dg_stack("lrmpc", sc, dg, settings)
    mpc, D, est = st.controller.mpc, [], None
    for k in range(sim.n_steps):
        m = sim.measure()[dg]
        out = st.controller.make_step(
            ControllerInput(k, m.t, m.x, m.i_o_dq, st.reference(m.t), est)
        )
        D.append(mpc.step_data.d.copy())
        est = st.estimator.make_step(k, m.i_o_dq)
        sim.make_step({dg: out.u})
    return mpc, np.array(D)


def _fresh_qp(mpc: TubeMPC, **choice) -> TubeQP:
    ds = mpc.design
    data = StepData(ds.n, ds.p, ds.q, ds.N, ds.hw_ref)
    return TubeQP(ds, data, dataclasses.replace(mpc.options, **choice))


def _exact_input(mpc: TubeMPC, d):
    """u = u~*_0 + K (x_t - x~*_0) of the exact solution of the sparse QP (or None)."""
    qp, ds = mpc.qp, mpc.design
    x, *rest = mpc.step_data.split(d)
    q, lo, up, _ = qp.sparse_vectors(x, *rest)
    try:
        z = exact_solution(qp.P, q, qp.A, lo, up)
    except NotSolved:
        return None
    X, U = qp.layout.unscale(z)
    return U[0] + ds.K @ (x - X[0])


def _replay(qp: TubeQP, mpc: TubeMPC, D):
    """Applied inputs (nan where not accepted) and iterations of a replay in order."""
    ds = mpc.design
    U, iters = [], []
    for d in D:
        qp.update(d)
        sol = qp.solve()
        iters.append(sol.iterations)
        if sol.accepted:
            U.append(sol.u_nom_0 + ds.K @ (d[: ds.n] - sol.x_nom_0))
        else:
            U.append(np.full(ds.m, np.nan))
            qp.cold_start()
    return np.array(U), np.array(iters)


@pytest.mark.parametrize(
    "name, tolerance", [("daqp", 2e-5), ("osqp condensed", 0.5), ("osqp sparse", 1.5)]
)
def test_captured_steps_against_the_exact_solution(captured, name, tolerance):
    """DAQP is exact: its plan is feasible and its objective is not above the reference
    optimum (1e-12 relative); its input is within 2e-5 V of the reference's. The input is
    not determined more finely than that: the cost normalised by r_u = 400 is flat in the
    state, and with lrmpc's trajectory stage reference two plans 5e-6 apart (scaled) differ
    by 3e-14 in objective (measured at step 400), which is below what Clarabel at 1e-12
    resolves (measured over the 200 steps: median 2.7e-10 V, max 4.2e-6 V). OSQP at eps
    1e-5: condensed max 0.056 V on one machine, 0.31 V on another (AMD EPYC, no AVX-512)
    whose cold first solve stopped 0.80 V away (its residuals meet eps before the flat
    direction converges; that step is allowed 3 x the tolerance); sparse max 1.06 V with
    lrmpc's trajectory reference (0.06-0.29 V with the steady one; README "Known
    limitations")."""
    mpc, D = captured
    qp = _fresh_qp(mpc, **SOLVERS[name])
    U, _ = _replay(qp, mpc, D)
    checked = 0
    for k in range(0, D.shape[0], 4):
        u_ref = _exact_input(mpc, D[k])
        assert u_ref is not None, f"step {k}: the captured QP has no reference solution"
        allowed = tolerance * (3 if k == 0 and name != "daqp" else 1)  # cold first solve
        assert np.abs(U[k] - u_ref).max() <= allowed, (k, U[k], u_ref)
        checked += 1
    assert checked == 200
    if name == "daqp":
        _assert_optimal_objectives(qp, mpc, D[::40])


def _assert_optimal_objectives(qp: TubeQP, mpc: TubeMPC, D):
    """The solver's plan z is feasible in the sparse QP and no worse than Clarabel's."""
    for d in D:
        qp.update(d)
        sol = qp.solve()
        x, *rest = mpc.step_data.split(d)
        q, lo, up, _ = mpc.qp.sparse_vectors(x, *rest)
        P = mpc.qp.P
        P_full = (P + sp.triu(P, 1).T).toarray()
        z_ref = exact_solution(P, q, mpc.qp.A, lo, up)
        z = sol.z
        Az = mpc.qp.A @ z
        assert max((Az - up).max(), (lo - Az).max()) <= 1e-9
        f, f_ref = (0.5 * v @ P_full @ v + q @ v for v in (z, z_ref))
        assert f <= f_ref + 1e-12 * (1.0 + abs(f_ref)), (f, f_ref)


def test_random_qps_near_the_captured_ones(captured):
    """Perturbed state, half-widths and load-current means: every QP the reference
    solves, DAQP solves to 3e-4 V (one workspace, active set carried over; measured 4e-6
    to 4e-5 V with the robust stage weights on one machine, up to 1.02e-4 V on another:
    the flat cost leaves the input that loosely determined); every QP
    the reference calls infeasible, DAQP rejects."""
    mpc, D = captured
    qp = _fresh_qp(mpc, **SOLVERS["daqp"])
    data = mpc.step_data
    rng = np.random.default_rng(0)
    feasible = infeasible = 0
    for k in rng.choice(D.shape[0], 120, replace=False):
        x, r, W, h1, h2 = (a.copy() for a in data.split(D[k]))
        x += rng.normal(0.0, [8, 8, 40, 40, 8, 8])
        W += rng.normal(0.0, 15.0, W.shape)
        h1 = rng.uniform(2.0, 60.0, h1.shape)
        h2 *= rng.uniform(0.1, 1.0)  # a learned L2, at most the design one
        d = np.concatenate([x, r, W.ravel(), h1, h2])
        u_ref = _exact_input(mpc, d)
        qp.update(d)
        sol = qp.solve()
        if u_ref is None:
            infeasible += 1
            assert not sol.accepted
            qp.cold_start()
            continue
        feasible += 1
        assert sol.accepted, sol.status
        u = sol.u_nom_0 + mpc.design.K @ (x - sol.x_nom_0)
        assert np.abs(u - u_ref).max() <= 3e-4
    assert feasible >= 60


def _random_system(rng, n, m):
    while True:
        A = rng.normal(size=(n, n)) / np.sqrt(n)
        A *= 1.02 / np.max(np.abs(np.linalg.eigvals(A)))
        B = rng.normal(size=(n, m))
        ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
        if np.linalg.matrix_rank(ctrb) == n:
            return LTIModel(A, B, rng.normal(size=(n, 2)) * 0.5, np.eye(n)[:m])


INITIAL_MODES = ("inner", "rpi", "measured")
TERMINAL_MODES = ("polytope", "equality", "none")


@pytest.mark.parametrize("initial", INITIAL_MODES)
@pytest.mark.parametrize("terminal", TERMINAL_MODES)
def test_random_generic_systems_in_every_mode(initial, terminal):
    rng = np.random.default_rng([INITIAL_MODES.index(initial), TERMINAL_MODES.index(terminal)])
    n, m = 4, 2
    model = _random_system(rng, n, m)
    cons = Constraints(Box.symmetric(np.full(n, 10.0)), Box.symmetric(np.full(m, 3.0)))
    options = TubeMPCOptions(initial_constraint=initial, terminal=terminal)
    mpc = TubeMPC(
        model, cons, BoxDisturbance([0.05, 0.05], L2=0.01), 5, np.eye(n), 0.1 * np.eye(m), options
    )
    qp, data = mpc.qp, mpc.step_data
    checked = 0
    for _ in range(30):
        x, r = rng.uniform(-2, 2, n), rng.uniform(-0.5, 0.5, m)
        W, h1 = rng.uniform(-0.1, 0.1, (5, 2)), rng.uniform(0.0, 0.05, 2)
        h2 = rng.uniform(0.0, 0.01, n)  # a learned L2 within the design's 0.01
        d = np.concatenate([x, r, W.ravel(), h1, h2])
        u_ref = _exact_input(mpc, d)
        data.load(x, r, W, h1, h2)
        qp.update(data.d)
        sol = qp.solve()
        if u_ref is None:
            assert not sol.accepted
            qp.cold_start()
            continue
        assert sol.accepted, sol.status
        np.testing.assert_allclose(sol.u_nom_0 + mpc.K @ (x - sol.x_nom_0), u_ref, atol=1e-6)
        checked += 1
    assert checked >= 15


@pytest.mark.parametrize("name", ["daqp", "osqp condensed"])
def test_double_integrator_with_a_large_state_box_never_falls_back(name):
    """Mayne et al. (2005) with X = [-1000, 1000] x [-1000, 2] and Omega_0 = S ('rpi'):
    Theorem 1 says the QP is always feasible. The default state scaling (the box's
    half-widths) made OSQP on the sparse QP stop at max_iter on feasible QPs; the
    condensed QP solves every one, and DAQP's solutions are exact."""
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    mpc = TubeMPC(
        LTIModel(A, B, np.eye(2), np.array([[1.0, 0.0]])),
        Constraints(Box([-1000.0, -1000.0], [1000.0, 2.0]), Box([-1.0], [1.0])),
        BoxDisturbance([0.1, 0.1]),
        N=9,
        Q=np.eye(2),
        R=np.array([[0.01]]),
        options=TubeMPCOptions(initial_constraint="rpi", **SOLVERS[name]),
    )
    rng = np.random.default_rng(0)
    x = np.array([-5.0, -2.0])
    for k in range(10_000):
        r = np.array([3.0 * np.sin(0.01 * k)])
        res = mpc.make_step(x, r)
        if name == "daqp" and k % 1000 == 0:
            u_ref = _exact_input(mpc, mpc.step_data.d)
            np.testing.assert_allclose(res.u, u_ref, atol=1e-6)
        w = rng.choice([-0.1, 0.1], 2) if k % 2 else rng.uniform(-0.1, 0.1, 2)
        x = A @ x + B @ res.u + w
        assert x[1] <= 2.0
    assert mpc.fallback_count == 0
    assert mpc.status_counts["optimal"] == 10_000


def test_osqp_tie_breaker_and_steady_state_iterations(captured):
    """A larger tie-breaker (aux_regularisation 1e-3 instead of 1e-4) never costs OSQP
    more steady-state iteration spikes (>= 60 iterations after step 500) and OSQP stays
    within 0.5 V of the exact input of its QP. Measured: with the old stage weights the
    default had spikes on 30-48 % of the steps (a bound of mu toggling, the tie-breaker its
    only curvature in the null space of G) and 1e-3 on 0-5 %; with the robust weights
    neither has any."""
    mpc, D = captured
    _, it_default = _replay(_fresh_qp(mpc, **SOLVERS["osqp condensed"]), mpc, D)
    U, it = _replay(_fresh_qp(mpc, aux_regularisation=1e-3, **SOLVERS["osqp condensed"]), mpc, D)
    spikes_default, spikes = np.mean(it_default[500:] >= 60), np.mean(it[500:] >= 60)
    assert spikes <= spikes_default + 0.01 and spikes < 0.1
    U_exact, _ = _replay(_fresh_qp(mpc, aux_regularisation=1e-3, **SOLVERS["daqp"]), mpc, D)
    assert np.abs(U - U_exact).max() < 0.5


@pytest.mark.xfail(
    strict=True,
    reason="open: with r_u = 400 the normalised cost is flat in the state and the "
    "tie-breaker on mu moves the exact input by up to ~10 V (README, Known limitations)",
)
def test_the_tie_breaker_does_not_move_the_exact_solution(captured):
    """The tie-breaker 1e-4 ||mu^||^2 only picks among equal optima: 1e-3 instead must
    give the same input (it did, to 1e-12 V, with the old stage weights)."""
    mpc, D = captured
    U_exact, _ = _replay(_fresh_qp(mpc, aux_regularisation=1e-3, **SOLVERS["daqp"]), mpc, D)
    U_exact_default, _ = _replay(_fresh_qp(mpc, **SOLVERS["daqp"]), mpc, D)
    assert np.abs(U_exact - U_exact_default).max() < 1e-6


def test_daqp_rejects_crossed_bounds_and_recovers():
    """DAQP reports 'optimal' for l_i > u_i; the solver checks the bounds itself."""
    raw = daqp.Model()
    raw.setup(np.eye(2), np.array([-1.0, -1.0]), np.array([[1.0, 1.0]]), np.ones(1), -np.ones(1))
    raw.update(bupper=np.full(1, -2.0), blower=np.full(1, -1.0))
    assert raw.solve()[2] == 1  # DAQP alone: "optimal"
    f, A = np.array([-1.0, -1.0]), np.array([[1.0, 1.0]])
    solver = DAQPSolver(np.eye(2), f, A, -np.ones(1), np.ones(1), 0, TubeMPCOptions())
    res = solver.solve(f, np.full(1, -1.0), np.full(1, -2.0))
    assert not res.accepted and res.status == "CROSSED_BOUNDS"
    res = solver.solve(f, -np.ones(1), np.ones(1))
    assert res.accepted
    np.testing.assert_allclose(res.z, [0.5, 0.5], atol=1e-12)


class _SlowUpdate:
    """A solver core whose data update takes 3 ms longer (every other call passes)."""

    def __init__(self, core, update_name):
        self._core, self._update_name = core, update_name

    def __getattr__(self, name):
        attr = getattr(self._core, name)
        if name != self._update_name:
            return attr

        def slow(*args, **kwargs):
            time.sleep(0.003)
            return attr(*args, **kwargs)

        return slow


@pytest.mark.parametrize("name", ["daqp", "osqp condensed", "osqp sparse"])
def test_qp_time_includes_the_solvers_data_update(captured, name):
    """qp_time_us is the wall time of the whole call into the solver: a data update
    that takes 3 ms longer (DAQP's LDP refresh, OSQP's vector update) shows in it,
    which the solvers' own solve_time leaves out."""
    mpc, D = captured
    qp = _fresh_qp(mpc, **SOLVERS[name])
    s = qp.solver
    if name == "daqp":
        s._model = _SlowUpdate(s._model, "update")
    elif s._fast is not None:
        s._fast = _SlowUpdate(s._fast, "update_data_vec")
    else:
        s._solver = _SlowUpdate(s._solver, "update")
    qp.update(D[300])
    sol = qp.solve()
    assert sol.accepted
    assert sol.qp_time_us >= 3000.0


def test_daqp_needs_the_condensed_formulation():
    with pytest.raises(ValueError, match="formulation"):
        TubeMPCOptions(solver="daqp", formulation="sparse")
    with pytest.raises(ValueError, match="solver"):
        TubeMPCOptions(solver="quadprog")
