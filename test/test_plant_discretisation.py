"""ZOH and delay-augmented discretisation (lrmpc_ros.model) against fine-step integration of
the continuous model (solve_ivp), and the simulator's period map against the same models."""

import numpy as np
import pytest
from reference.helpers import scenario
from scipy.integrate import solve_ivp

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.model import (
    continuous_matrices,
    delay_augmented_model,
    plain_model,
)
from plant_sim_node.simulator import make_simulator

P = DGParameters()
RTOL = 1e-11


def integrate(A, B, E, x0, pieces):
    """x after consecutive pieces [(duration, u, i_o)] of piecewise-constant inputs."""
    x = np.array(x0, dtype=float)
    for T, u, w in pieces:
        sol = solve_ivp(
            lambda t, x, u=u, w=w: A @ x + B @ u + E @ w,
            (0.0, T),
            x,
            method="DOP853",
            rtol=RTOL,
            atol=1e-9,
        )
        x = sol.y[:, -1]
    return x


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plain_zoh_model_matches_integration(seed):
    rng = np.random.default_rng(seed)
    A, B, E = continuous_matrices(P.R_f, P.L_f, P.C_f, P.omega_0)
    m = plain_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s)
    x = rng.normal([490, 0, 300, -100], [20, 20, 200, 200])
    for _ in range(5):
        u, w = rng.normal(490, 50, 2), rng.normal(0, 300, 2)
        ref = integrate(A, B, E, x, [(P.T_s, u, w)])
        x_next = m.step(x, u, w)
        assert np.max(np.abs(x_next - ref)) < 1e-8 * np.max(np.abs(ref))
        x = ref


@pytest.mark.parametrize("seed", [0, 1])
def test_delay_augmented_model_matches_integration(seed):
    rng = np.random.default_rng(seed)
    A, B, E = continuous_matrices(P.R_f, P.L_f, P.C_f, P.omega_0)
    m = delay_augmented_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s, P.delay)
    x = rng.normal([490, 0, 300, -100], [20, 20, 200, 200])
    u_prev = rng.normal(490, 50, 2)
    for _ in range(5):
        u, w = rng.normal(490, 50, 2), rng.normal(0, 300, 2)
        ref = integrate(A, B, E, x, [(P.delay, u_prev, w), (P.T_s - P.delay, u, w)])
        z_next = m.step(np.concatenate([x, u_prev]), u, w)
        assert np.max(np.abs(z_next[:4] - ref)) < 1e-8 * np.max(np.abs(ref))
        assert np.array_equal(z_next[4:], u)
        x, u_prev = ref, u
    # ignoring the delay is a real error at this delay (202 of 250 us)
    m0 = plain_model(P.R_f, P.L_f, P.C_f, P.omega_0, P.T_s)
    u_new = u_prev + 50.0
    assert (
        np.max(np.abs(m0.step(x, u_new, w) - m.step(np.concatenate([x, u_prev]), u_new, w)[:4]))
        > 1.0
    )


def test_simulator_period_map_equals_delay_augmented_model_on_true_plant():
    """No load: the plant's step must be the exact delay-augmented map of the true filter."""
    sc = scenario([], duration=0.005)
    sim = make_simulator(sc, seed=0)
    pt = sim.true_params["dg1"]
    m = delay_augmented_model(pt.R_f, pt.L_f, pt.C_f, pt.omega_0, pt.T_s, pt.delay)
    rng = np.random.default_rng(3)
    z = np.concatenate([sim.state("dg1"), sim.u_prev["dg1"]])
    while not sim.done:
        u = rng.normal([490, 10], 60, 2)
        sim.make_step({"dg1": u})
        z = m.step(z, u, np.zeros(2))
        assert np.max(np.abs(sim.state("dg1") - z[:4])) < 1e-9 * np.max(np.abs(z[:4]))
    # and the nominal model differs from the true plant (the uncertainty is applied)
    pn = sim.nominal_params["dg1"]
    assert pn.L_f * 1.2 == pytest.approx(pt.L_f) and pn.C_f * 1.1 == pytest.approx(pt.C_f)


@pytest.mark.parametrize("input_moments", [False, True])
def test_network_sub_step_moments_match_quadrature(input_moments):
    """Network.discrete against the defining integrals int_0^h e^{A(h-s)} X s^m ds (X = B_c,
    G_c; m = 0, 1, 2), evaluated by Gauss-Legendre quadrature of e^{A(h-s)} from an
    eigendecomposition: two DGs, the bus, two lines and a connected constant-power load."""
    from plant_sim_node.scenario import load_scenario

    sim = make_simulator(load_scenario("two-dg-droop"))
    net = sim.network
    cfg = frozenset({"z1", "cpl1"})
    h = 23e-6  # the sub-step after the delay instant
    blk = net.discrete(cfg, h, input_moments=input_moments)
    A, B, G, _ = net.continuous(cfg)
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    nodes, weights = np.polynomial.legendre.leggauss(40)
    s = 0.5 * h * (nodes + 1.0)
    moments = {m: np.zeros((net.n, net.n_u + net.n_r), dtype=complex) for m in (0, 1, 2)}
    X = np.hstack([B, G])
    for sj, wj in zip(s, 0.5 * h * weights, strict=True):
        E = (V * np.exp(lam * (h - sj))) @ Vi @ X
        for m in moments:
            moments[m] += wj * sj**m * E
    ref = {m: M.real for m, M in moments.items()}
    nu = net.n_u
    pairs = [(blk.Gamma_U, ref[0][:, :nu]), (blk.Gamma_r, ref[0][:, nu:])]
    pairs += [(blk.Gamma_r1, ref[1][:, nu:]), (blk.Gamma_r2, ref[2][:, nu:])]
    if input_moments:
        pairs += [(blk.Gamma_U1, ref[1][:, :nu]), (blk.Gamma_U2, ref[2][:, :nu])]
    else:
        assert blk.Gamma_U1 is None and blk.Gamma_U2 is None
    for got, want in pairs:
        assert np.max(np.abs(got - want)) < 1e-9 * np.max(np.abs(want))
    # the same exponential with or without the input chain
    other = net.discrete(cfg, h, input_moments=not input_moments)
    assert np.allclose(other.Phi, blk.Phi, rtol=1e-12, atol=1e-14)
