"""Linear part of the microgrid in the dq frame: state layout, matrices, exact discretisation.

All dynamic elements (per DG: LC filter; per load: its current or exosystem states) are
stacked into one state vector z with

    dz/dt = A_c(cfg) z + B_c U + G_c(cfg) r,        outputs y = C_out(cfg) z

where U stacks the inverter voltages of the DGs (2 per DG), r the nonlinear current
references of the constant-power loads (2 each) and cfg is the set of connected loads.
Per DG the output block is [v_d, v_q, i_fd, i_fq, i_od, i_oq] (i_o = sum of the currents of
the loads connected to its terminal). Frame speed: omega_0 of the DGs (all equal).

Discretisation is exact for piecewise-constant U, r (Van Loan block exponential), cached
per (cfg, sub-step length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from lrmpc_ros.common.dg import DGParameters
from plant_sim_node.loads import I2, J2, LoadModel

N_OUT_PER_DG = 6
OUT_NAMES = ("v_d", "v_q", "i_fd", "i_fq", "i_od", "i_oq")


@dataclass(frozen=True)
class DiscreteBlock:
    """Exact map over one sub-step of length h for U held and r(t+s) = r0 + s r1 + s^2 r2:

    z(t+h) = Phi z(t) + Gamma_U U + Gamma_r r0 + Gamma_r1 r1 + Gamma_r2 r2,
    Gamma_r<m> = int_0^h e^{A(h-s)} G s^m ds.
    """

    Phi: np.ndarray
    Gamma_U: np.ndarray
    Gamma_r: np.ndarray
    Gamma_r1: np.ndarray
    Gamma_r2: np.ndarray


class Network:
    """State layout and matrices of N DGs with loads at their terminals."""

    def __init__(self, dgs: dict[str, DGParameters], loads: list[LoadModel]):
        if not dgs:
            raise ValueError("at least one DG")
        self.dg_names = tuple(dgs)
        self.dg_params = dict(dgs)
        omegas = {p.omega_0 for p in dgs.values()}
        if len(omegas) != 1:
            raise ValueError("all DGs must share f_0 (one dq frame)")
        self.omega = omegas.pop()
        self.loads = list(loads)
        self.slices: dict[str, slice] = {}
        n = 0
        for g in self.dg_names:
            for suffix in ("v", "i_f"):
                self.slices[f"{g}.{suffix}"] = slice(n, n + 2)
                n += 2
        for ld in self.loads:
            if ld.bus not in dgs:
                raise ValueError(f"load {ld.name!r}: unknown bus {ld.bus!r}")
            for suffix in ld.state_names:
                self.slices[f"{ld.name}.{suffix}"] = slice(n, n + 2)
                n += 2
        self.n = n
        self.n_u = 2 * len(self.dg_names)
        self.r_slices: dict[str, slice] = {}
        m = 0
        for ld in self.loads:
            if ld.n_inputs:
                self.r_slices[ld.name] = slice(m, m + ld.n_inputs)
                m += ld.n_inputs
        self.n_r = m
        self.n_out = N_OUT_PER_DG * len(self.dg_names)
        self.nonlinear_loads = [ld for ld in self.loads if ld.n_inputs]
        self._cont_cache: dict[frozenset, tuple] = {}
        self._disc_cache: dict[tuple, DiscreteBlock] = {}

    # ------------------------------------------------------------------------------
    def own_slices(self, ld: LoadModel) -> dict[str, slice]:
        return {s: self.slices[f"{ld.name}.{s}"] for s in ld.state_names}

    def continuous(self, cfg: frozenset):
        """(A_c, B_c, G_c, C_out) for the set cfg of connected load names."""
        key = frozenset(cfg)
        hit = self._cont_cache.get(key)
        if hit is not None:
            return hit
        n, w = self.n, self.omega
        A = np.zeros((n, n))
        B = np.zeros((n, self.n_u))
        G = np.zeros((n, self.n_r))
        C_out = np.zeros((self.n_out, n))
        C_io = {g: np.zeros((2, n)) for g in self.dg_names}
        for ld in self.loads:
            g = ld.bus
            r_sl = self.r_slices.get(ld.name)
            ld.stamp(
                A, G, C_io[g], self.own_slices(ld), self.slices[f"{g}.v"], r_sl, ld.name in key
            )
        for j, g in enumerate(self.dg_names):
            p = self.dg_params[g]
            sv, sf = self.slices[f"{g}.v"], self.slices[f"{g}.i_f"]
            A[sv, sv] += -w * J2
            A[sv, sf] += I2 / p.C_f
            A[sv, :] -= C_io[g] / p.C_f
            A[sf, sv] += -I2 / p.L_f
            A[sf, sf] += -w * J2 - (p.R_f / p.L_f) * I2
            B[sf, 2 * j : 2 * j + 2] = I2 / p.L_f
            o = N_OUT_PER_DG * j
            C_out[o : o + 2, sv] = I2
            C_out[o + 2 : o + 4, sf] = I2
            C_out[o + 4 : o + 6, :] = C_io[g]
        out = (A, B, G, C_out)
        self._cont_cache[key] = out
        return out

    def discrete(self, cfg: frozenset, h: float) -> DiscreteBlock:
        """Exact sub-step map over length h (cached; h rounded to 1e-12 s for the key).

        Van Loan: expm of [[A, B, G, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, I, 0], [0, 0, 0, 0, I],
        [0, 0, 0, 0, 0]] h gives Phi, int e^{A(h-s)} [B, G] ds, int e^{A(h-s)} G s ds and
        int e^{A(h-s)} G s^2/2 ds (polynomial hold of the nonlinear inputs).
        """
        key = (frozenset(cfg), round(h * 1e12))
        hit = self._disc_cache.get(key)
        if hit is not None:
            return hit
        A, B, G, _ = self.continuous(cfg)
        n, mu, mr = self.n, self.n_u, self.n_r
        N = n + mu + 3 * mr
        r0, r1, r2 = n + mu, n + mu + mr, n + mu + 2 * mr
        M = np.zeros((N, N))
        M[:n, :n] = A
        M[:n, n:r0] = B
        M[:n, r0:r1] = G
        M[r0:r1, r1:r2] = np.eye(mr)
        M[r1:r2, r2:] = np.eye(mr)
        F = expm(M * h)
        blk = DiscreteBlock(
            F[:n, :n].copy(),
            F[:n, n:r0].copy(),
            F[:n, r0:r1].copy(),
            F[:n, r1:r2].copy(),
            2.0 * F[:n, r2:],
        )
        self._disc_cache[key] = blk
        return blk

    # ------------------------------------------------------------------------------
    def initial_state(self, cfg: frozenset, v_init: dict[str, complex], mode: dict[str, str]):
        """Initial z and the matching inverter voltages U (steady state at v_init, or zero).

        Per DG with mode 'steady_state': bus voltage v_init[g], the connected loads at their
        fundamental steady state, filter current and inverter voltage from the filter's
        steady-state equations. Harmonic exosystem states always start at their phase at
        t = 0 (they run whether connected or not). 'zero': everything zero at that DG.
        """
        z = np.zeros(self.n)
        U = np.zeros(self.n_u)
        w = self.omega
        for ld in self.loads:
            init_exo = getattr(ld, "initial_exo", None)
            if init_exo is not None:
                for s, val in init_exo().items():
                    z[self.slices[f"{ld.name}.{s}"]] = (val.real, val.imag)
        for j, g in enumerate(self.dg_names):
            if mode[g] != "steady_state":
                continue
            p = self.dg_params[g]
            v = complex(v_init[g])
            i_o = 0j
            for ld in self.loads:
                if ld.bus != g or ld.name not in cfg:
                    continue
                i_o += ld.steady_current(v)
                for s, val in ld.steady_states(v).items():
                    z[self.slices[f"{ld.name}.{s}"]] = (val.real, val.imag)
            i_f = i_o + 1j * w * p.C_f * v
            u = v + complex(p.R_f, w * p.L_f) * i_f
            z[self.slices[f"{g}.v"]] = (v.real, v.imag)
            z[self.slices[f"{g}.i_f"]] = (i_f.real, i_f.imag)
            U[2 * j : 2 * j + 2] = (u.real, u.imag)
        return z, U
