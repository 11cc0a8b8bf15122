"""The linear part of the microgrid: state layout, matrices, exact discretisation, steady state.

One model for every scenario (docs/plant.md, docs/multi_dg.md): N DGs, network buses and
lines (both lists empty without a ``network`` section: then each DG feeds the loads at its
own terminal), and the loads. All states are written in ONE common dq frame rotating at
omega_0 (angle theta_0 = omega_0 t):

* per DG: its LC filter (capacitor voltage v, inductor current i_f; true R_f, L_f, C_f),
* per network bus: the voltage of its shunt capacitor C_b (+ optional conductance),
* per line: its current (series R-L, positive from ``from`` to ``to``),
* per load: its states (loads.py), stamped at its bus (a DG terminal or a network bus).

Writing an inductor or a capacitor in a frame rotating at omega_0 is exact for any actual
frequency (the frame speed only appears in the j omega_0 L, j omega_0 C terms), so the
linear part is LTI and independent of the DGs' droop frequencies:

    dz/dt = A_c(cfg) z + B_c U + G_c(cfg) r,        outputs y = C_out(cfg) z

U stacks the inverter voltages of the DGs (2 per DG, common frame), r the nonlinear current
references of the constant-power loads (2 each) and cfg is the set of connected loads. The
outputs are per DG [v_d, v_q, i_fd, i_fq, i_od, i_oq] (i_o = current into the DG's loads and
lines), then per network bus [v_d, v_q]. How each DG's own frame turns against the common
one is frames.py's business.

Line impedances are given in ohm on the 13.8 kV side (``side: hv``, Table I) and referred to
the 600 V side by (600/13800)^2; all voltages and currents of the model are 600 V-side
quantities. Each DG's transformer is ideal but for an optional leakage impedance
(``network.transformer``, per unit on the DG's rating) added in series to the DG's line; its
Y/Delta 30 degree shift is the same for every DG and is left out (it only relabels the angle
of the 13.8 kV quantities).

Discretisation is exact for inputs that are polynomials of degree <= 2 over a sub-step
(Van Loan block exponential), cached per (cfg, sub-step length).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from lrmpc_ros.common.dg import DGParameters
from plant_sim_node.loads import (
    I2,
    J2,
    ConstantImpedanceLoad,
    ConstantPowerLoad,
    HarmonicLoad,
    LoadModel,
)
from plant_sim_node.scenario import INITIAL_STATES, NetworkSpec

N_OUT_PER_DG = 6


@dataclass(frozen=True)
class DiscreteBlock:
    """Exact map over one sub-step of length h for U(t+s) = U0 + s U1 + s^2 U2 and
    r(t+s) = r0 + s r1 + s^2 r2:

    z(t+h) = Phi z(t) + Gamma_U U0 + Gamma_U1 U1 + Gamma_U2 U2
             + Gamma_r r0 + Gamma_r1 r1 + Gamma_r2 r2,
    Gamma_X<m> = int_0^h e^{A(h-s)} X s^m ds  (X = B_c for U, G_c for r).

    Gamma_U1, Gamma_U2 are None unless asked for (``Network.discrete(input_moments=True)``):
    they are needed only where the DGs' frames turn against the common frame.
    """

    Phi: np.ndarray
    Gamma_U: np.ndarray
    Gamma_r: np.ndarray
    Gamma_r1: np.ndarray
    Gamma_r2: np.ndarray
    Gamma_U1: np.ndarray | None = None
    Gamma_U2: np.ndarray | None = None


@dataclass(frozen=True)
class Line:
    name: str
    from_bus: str
    to_bus: str
    R: float  # [ohm], 600 V side
    L: float  # [H], 600 V side


def rot(angle: float) -> np.ndarray:
    """Rotation of a dq pair by angle [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


class Network:
    """State layout and matrices of N DGs, network buses, lines and loads (common frame)."""

    def __init__(
        self,
        dgs: dict[str, DGParameters],
        loads: list[LoadModel],
        spec: NetworkSpec | None = None,
    ):
        if not dgs:
            raise ValueError("dgs: at least one DG")
        self.dg_names = tuple(dgs)
        self.dg_params = dict(dgs)
        omegas = {p.omega_0 for p in dgs.values()}
        if len(omegas) != 1:
            raise ValueError("dgs: all DGs must share f_0 (the common frame's speed)")
        self.omega = omegas.pop()
        first = next(iter(dgs.values()))
        self.v_rated = first.v_peak
        self.V_ll = first.V_base
        self._place_buses_and_lines(spec, first.transformer_ratio**2)
        self.loads = list(loads)
        self._lay_out_states()
        self.n_u = 2 * len(self.dg_names)
        self.n_out_dg = N_OUT_PER_DG * len(self.dg_names)
        self.n_out = self.n_out_dg + 2 * len(self.bus_names)
        self.nonlinear_loads = [ld for ld in self.loads if ld.n_inputs]
        self._cont_cache: dict[frozenset, tuple] = {}
        self._disc_cache: dict[tuple, DiscreteBlock] = {}

    def _place_buses_and_lines(self, spec: NetworkSpec | None, ratio2: float) -> None:
        """Bus shunts and lines referred to the 600 V side, transformer leakage folded in."""
        w = self.omega
        buses = spec.buses if spec is not None else {}
        self.bus_names = tuple(buses)
        # shunt: Q = V_LL^2 omega C (capacitive var at rated voltage); G = P / V_LL^2
        self.bus_C = {b: bs.shunt_Q / (self.V_ll**2 * w) for b, bs in buses.items()}
        self.bus_G = {b: bs.shunt_P / self.V_ll**2 for b, bs in buses.items()}
        self.lines: list[Line] = []
        tr = spec.transformer if spec is not None else None
        for ln in spec.lines if spec is not None else ():
            k = ratio2 if ln.side == "hv" else 1.0
            R, L = ln.R * k, ln.X * k / w
            for end in (ln.from_bus, ln.to_bus):
                if tr is not None and end in self.dg_params:
                    zb = self.dg_params[end].z_base
                    R += tr.R_pu * zb
                    L += tr.X_pu * zb / w
            self.lines.append(Line(ln.name, ln.from_bus, ln.to_bus, R, L))

    def _lay_out_states(self) -> None:
        """One state vector: DG filters, bus voltages, line currents, load states (dq pairs);
        then the nonlinear inputs r of the constant-power loads."""
        nodes = set(self.dg_names) | set(self.bus_names)
        names = [f"{g}.{s}" for g in self.dg_names for s in ("v", "i_f")]
        names += [f"{b}.v" for b in self.bus_names] + [f"{ln.name}.i" for ln in self.lines]
        for ld in self.loads:
            if ld.bus not in nodes:
                raise ValueError(f"load {ld.name!r}: unknown bus {ld.bus!r}")
            names += [f"{ld.name}.{s}" for s in ld.state_names]
        self.slices: dict[str, slice] = {nm: slice(2 * i, 2 * i + 2) for i, nm in enumerate(names)}
        self.n = 2 * len(names)
        self.r_slices: dict[str, slice] = {}
        m = 0
        for ld in self.loads:
            if ld.n_inputs:
                self.r_slices[ld.name] = slice(m, m + ld.n_inputs)
                m += ld.n_inputs
        self.n_r = m

    # ------------------------------------------------------------------------------
    def own_slices(self, ld: LoadModel) -> dict[str, slice]:
        return {s: self.slices[f"{ld.name}.{s}"] for s in ld.state_names}

    def bus_out_index(self, bus: str) -> int:
        """Row of the bus voltage (2 rows) in the output vector."""
        return self.n_out_dg + 2 * self.bus_names.index(bus)

    def harmonic_components(self, ld: HarmonicLoad) -> list[tuple[slice, int]]:
        """(state slice, multiplier) per exosystem component: a shift Delta of the load's
        reference angle rotates that component's dq phasor by multiplier * Delta
        (+h for positive-sequence orders and the fundamental, -h for negative sequence)."""
        out = []
        for suffix, nspeed, _ in ld.components:
            h = 1 if suffix == "w1" else int(suffix[1:])
            out.append((self.slices[f"{ld.name}.{suffix}"], h if nspeed >= 0 else -h))
        return out

    def continuous(self, cfg: frozenset):
        """(A_c, B_c, G_c, C_out) for the set cfg of connected load names (common frame)."""
        key = frozenset(cfg)
        hit = self._cont_cache.get(key)
        if hit is not None:
            return hit
        n, w = self.n, self.omega
        A = np.zeros((n, n))
        B = np.zeros((n, self.n_u))
        G = np.zeros((n, self.n_r))
        C_out = np.zeros((self.n_out, n))
        nodes = self.dg_names + self.bus_names
        C_io = {b: np.zeros((2, n)) for b in nodes}  # current drawn by the loads at bus b
        for ld in self.loads:
            ld.stamp(
                A,
                G,
                C_io[ld.bus],
                self.own_slices(ld),
                self.slices[f"{ld.bus}.v"],
                self.r_slices.get(ld.name),
                ld.name in key,
            )
        C_line = self._stamp_lines(A, nodes)  # current leaving each node into the lines
        for j, g in enumerate(self.dg_names):
            p = self.dg_params[g]
            sv, sf = self.slices[f"{g}.v"], self.slices[f"{g}.i_f"]
            i_o = C_io[g] + C_line[g]
            A[sv, sv] += -w * J2
            A[sv, sf] += I2 / p.C_f
            A[sv, :] -= i_o / p.C_f
            A[sf, sv] += -I2 / p.L_f
            A[sf, sf] += -w * J2 - (p.R_f / p.L_f) * I2
            B[sf, 2 * j : 2 * j + 2] = I2 / p.L_f
            o = N_OUT_PER_DG * j
            C_out[o : o + 2, sv] = I2
            C_out[o + 2 : o + 4, sf] = I2
            C_out[o + 4 : o + 6, :] = i_o
        for b in self.bus_names:
            sv = self.slices[f"{b}.v"]
            C = self.bus_C[b]
            A[sv, sv] += -w * J2 - (self.bus_G[b] / C) * I2
            A[sv, :] -= (C_io[b] + C_line[b]) / C
            o = self.bus_out_index(b)
            C_out[o : o + 2, sv] = I2
        out = (A, B, G, C_out)
        self._cont_cache[key] = out
        return out

    def _stamp_lines(self, A: np.ndarray, nodes) -> dict[str, np.ndarray]:
        """Line rows of A; returns per node the map z -> current leaving it into the lines."""
        w = self.omega
        C_line = {b: np.zeros((2, self.n)) for b in nodes}
        for ln in self.lines:
            s = self.slices[f"{ln.name}.i"]
            C_line[ln.from_bus][:, s] += I2
            C_line[ln.to_bus][:, s] -= I2
            sa, sb = self.slices[f"{ln.from_bus}.v"], self.slices[f"{ln.to_bus}.v"]
            A[s, sa] += I2 / ln.L
            A[s, sb] -= I2 / ln.L
            A[s, s] += -w * J2 - (ln.R / ln.L) * I2
        return C_line

    def discrete(self, cfg: frozenset, h: float, input_moments: bool = False) -> DiscreteBlock:
        """Exact sub-step maps over length h (cached; h rounded to 1e-12 s for the key).

        One Van Loan exponential of [[A, B, G, 0, 0], [0, 0, 0, I, 0], [0, 0, 0, 0, I], 0] h
        whose chain of integrators carries the inputs held as polynomials: r always (the
        constant-power references), U too with ``input_moments`` (a DG frame turning against
        the common one makes the inverter voltage a polynomial in the common frame).
        """
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be finite and > 0, got {h!r}")
        key = (frozenset(cfg), round(h * 1e12), input_moments)
        hit = self._disc_cache.get(key)
        if hit is not None:
            return hit
        A, B, G, _ = self.continuous(cfg)
        n, mu, mr = self.n, self.n_u, self.n_r
        m = mu + mr
        c = m if input_moments else mr  # inputs with first and second moments
        M = np.zeros((n + m + 2 * c, n + m + 2 * c))
        M[:n, :n] = A
        M[:n, n : n + mu] = B
        M[:n, n + mu : n + m] = G
        M[n + m - c : n + m, n + m : n + m + c] = np.eye(c)
        M[n + m : n + m + c, n + m + c :] = np.eye(c)
        F = expm(M * h)
        g0, g1, g2 = F[:n, n : n + m], F[:n, n + m : n + m + c], 2.0 * F[:n, n + m + c :]
        blk = DiscreteBlock(
            F[:n, :n].copy(),
            g0[:, :mu].copy(),
            g0[:, mu:].copy(),
            g1[:, c - mr :].copy(),
            g2[:, c - mr :].copy(),
            g1[:, :mu].copy() if input_moments else None,
            g2[:, :mu].copy() if input_moments else None,
        )
        self._disc_cache[key] = blk
        return blk

    # ------------------------------------------------------------------------------
    def _load_current_parts(self, ld: LoadModel):
        """(admittance y, injection function of (v, ref angle)) of a load's fundamental."""
        if isinstance(ld, ConstantImpedanceLoad):
            return ld.steady_current(1.0 + 0j), None
        if isinstance(ld, HarmonicLoad):
            if ld.spec.fundamental == "impedance":
                return ld.impedance.steady_current(1.0 + 0j), None
            i1 = ld.components[0][2]
            return 0j, (lambda v, ang, i1=i1: i1 * cmath.exp(1j * ang))
        if isinstance(ld, ConstantPowerLoad):
            return 0j, (lambda v, ang, ld=ld: ld.steady_current(v))
        raise TypeError(f"no steady-state model for load {ld.name!r}")

    def solve_phasors(self, cfg: frozenset, v_dg: dict[str, complex], tol=1e-12, max_iter=200):
        """Fundamental steady state at omega_0 with the DG terminal voltages given.

        Returns (bus voltages {bus: V}, line currents {line: I}). Linear loads enter the nodal
        admittance matrix; current-source fundamentals (referred to their bus angle) and
        constant-power loads are injections, found by fixed-point iteration."""
        w = self.omega
        nb = len(self.bus_names)
        idx = {b: i for i, b in enumerate(self.bus_names)}
        Y = np.zeros((nb, nb), dtype=complex)
        rhs0 = np.zeros(nb, dtype=complex)
        for b in self.bus_names:
            Y[idx[b], idx[b]] += self.bus_G[b] + 1j * w * self.bus_C[b]
        for ln in self.lines:
            y = 1.0 / complex(ln.R, w * ln.L)
            for a, c in ((ln.from_bus, ln.to_bus), (ln.to_bus, ln.from_bus)):
                if a in idx:
                    Y[idx[a], idx[a]] += y
                    if c in idx:
                        Y[idx[a], idx[c]] -= y
                    else:
                        rhs0[idx[a]] += y * v_dg[c]
        inj = []
        for ld in self.loads:
            if ld.bus not in idx or ld.name not in cfg:
                continue
            y, f = self._load_current_parts(ld)
            Y[idx[ld.bus], idx[ld.bus]] += y
            if f is not None:
                inj.append((idx[ld.bus], f))
        V = np.linalg.solve(Y, rhs0) if nb else np.zeros(0, dtype=complex)
        for _ in range(max_iter if inj else 0):
            rhs = rhs0.copy()
            for i, f in inj:
                rhs[i] -= f(V[i], cmath.phase(V[i]) if abs(V[i]) > 0 else 0.0)
            V_new = np.linalg.solve(Y, rhs)
            done = np.max(np.abs(V_new - V)) < tol * self.v_rated
            V = V_new
            if done:
                break
        buses = {b: complex(V[idx[b]]) for b in self.bus_names}
        allv = {**{g: complex(v_dg[g]) for g in self.dg_names}, **buses}
        lines = {
            ln.name: (allv[ln.from_bus] - allv[ln.to_bus]) / complex(ln.R, w * ln.L)
            for ln in self.lines
        }
        return buses, lines

    def initial_state(self, cfg: frozenset, v_init: dict[str, complex], modes: dict[str, str]):
        """Initial z, inverter voltages U (own frames = common frame at t = 0) and the
        reference angle of every harmonic load ({name: angle}).

        Per DG with mode 'steady_state': terminal at v_init[g], the network and the loads
        connected at t = 0 at their fundamental steady state (solve_phasors), filter current
        and inverter voltage from the filter's steady-state equations (true parameters).
        'zero': that DG and its loads at zero; with buses or lines (DGs coupled) every DG
        needs the same mode. Harmonic exosystems start at their phase at t = 0 (they run
        whether connected or not), rotated to their bus voltage's angle at a network bus.
        """
        z = np.zeros(self.n)
        U = np.zeros(self.n_u)
        angles: dict[str, float] = {}
        for ld in self.loads:
            if isinstance(ld, HarmonicLoad):
                for s, val in ld.initial_exo().items():
                    z[self.slices[f"{ld.name}.{s}"]] = (val.real, val.imag)
                angles[ld.name] = 0.0
        for g in self.dg_names:
            if modes[g] not in INITIAL_STATES:
                raise ValueError(f"initial_state of {g}: {modes[g]!r}; one of {INITIAL_STATES}")
        steady = [g for g in self.dg_names if modes[g] == "steady_state"]
        if not steady:
            return z, U, angles
        if (self.bus_names or self.lines) and len(steady) != len(self.dg_names):
            raise ValueError("all DGs of a network need the same initial_state")
        buses, lines = self.solve_phasors(cfg, v_init)
        allv = {**{g: complex(v_init[g]) for g in steady}, **buses}
        for b, v in buses.items():
            z[self.slices[f"{b}.v"]] = (v.real, v.imag)
        for ln in self.lines:
            i = lines[ln.name]
            z[self.slices[f"{ln.name}.i"]] = (i.real, i.imag)
        i_o = self._steady_loads(z, cfg, allv, set(buses), angles)
        for ln in self.lines:
            i_o[ln.from_bus] += lines[ln.name]
            i_o[ln.to_bus] -= lines[ln.name]
        w = self.omega
        for j, g in enumerate(self.dg_names):
            if g not in allv:
                continue
            p = self.dg_params[g]
            v = allv[g]
            i_f = i_o[g] + 1j * w * p.C_f * v
            u = v + complex(p.R_f, w * p.L_f) * i_f
            z[self.slices[f"{g}.v"]] = (v.real, v.imag)
            z[self.slices[f"{g}.i_f"]] = (i_f.real, i_f.imag)
            U[2 * j : 2 * j + 2] = (u.real, u.imag)
        return z, U, angles

    def _steady_loads(self, z, cfg, allv: dict[str, complex], buses: set, angles) -> dict:
        """Steady states of the loads at the bus voltages allv (written into z), the harmonic
        exosystems rotated to their network bus' angle (into angles); returns the current
        drawn by the connected loads per bus."""
        i_load = dict.fromkeys(allv, 0j)
        for ld in self.loads:
            if ld.bus not in allv:  # a DG starting from zero
                continue
            v = allv[ld.bus]
            if isinstance(ld, HarmonicLoad) and ld.bus in buses and abs(v) > 0:
                angles[ld.name] = cmath.phase(v)
                for sl, mult in self.harmonic_components(ld):
                    z[sl] = rot(mult * angles[ld.name]) @ z[sl]
            if ld.name not in cfg:
                continue
            if isinstance(ld, HarmonicLoad):
                i_load[ld.bus] += self._harmonic_fundamental(ld, v, angles[ld.name])
                if "i1" in ld.state_names:
                    val = ld.impedance.steady_current(v)
                    z[self.slices[f"{ld.name}.i1"]] = (val.real, val.imag)
                continue
            i_load[ld.bus] += ld.steady_current(v)
            for s, val in ld.steady_states(v).items():
                z[self.slices[f"{ld.name}.{s}"]] = (val.real, val.imag)
        return i_load

    @staticmethod
    def _harmonic_fundamental(ld: HarmonicLoad, v: complex, ang: float) -> complex:
        if ld.spec.fundamental == "impedance" or ang == 0.0:
            return ld.steady_current(v)
        return ld.components[0][2] * cmath.exp(1j * ang)
