"""Microgrid plant simulator: the true plant the controllers act on (do-mpc-like step API).

    sim = make_simulator("single-dg-harmonic", seed=0)
    while not sim.done:
        m = sim.measure()["dg1"]          # noisy sample at t_k (repeatable for the same k)
        sim.make_step({"dg1": u})              # u computed from m; applied after the delay

    sim = make_simulator("two-dg-droop")  # a network: each DG in its own (droop) frame
    sim.make_step({"dg1": u1, "dg2": u2}, frequencies={"dg1": 59.8, "dg2": 59.8})

Integration (see docs/plant.md): the LC filters, the network and all load states form one
LTI system in the common frame (network.py); each sampling period T_s is split into
``substeps`` uniform fine steps (T_s/10 = 25 us by default) plus the delay instant of each DG
(202 us), and every sub-step is integrated exactly by a precomputed matrix exponential with
the inverter voltage held in the DG's dq frame (the modulator rotates it with the frame: an
average inverter model, no PWM); how a DG frame turning against the common one enters is
frames.py. Harmonic currents are exosystem states, so they are exact too; only the
constant-power load's current reference is approximated: evaluated at each sub-step start
and extrapolated over the sub-step by the quadratic through its last three values (third
order in the 25 us sub-step). When no constant-power load is connected and no load switches
inside the period, the whole period, including the fine samples, is one precomputed matrix
product.

Timing convention: the command u_k passed to make_step() at sample k takes effect at
t_k + delay; on [t_k, t_k + delay) the previous applied command still acts. The state at a
switching instant is the one after the switching (right-continuous): a load switched on at
t_k is seen in the sample at k.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.signals import Measurement
from lrmpc_ros.common.timegrid import grid_index
from plant_sim_node.frames import DGFrames
from plant_sim_node.loads import LoadModel, make_load
from plant_sim_node.log import SimulationLog
from plant_sim_node.network import N_OUT_PER_DG, Network
from plant_sim_node.scenario import PLLSpec, Scenario, load_scenario

_PS = 1e12  # time keys in picoseconds (integers) so that grid arithmetic is exact
_NOISE_CHUNK = 4096


@dataclass(frozen=True)
class _Sub:
    start_ps: int
    length: float
    sel: tuple[bool, ...]  # per DG: the new command is active on this sub-step
    grid_j: int | None  # index on the uniform fine grid, or None (delay instant)


def make_simulator(
    scenario: Scenario | str | os.PathLike, seed: int = 0, *, force_substep_loop: bool = False
) -> MicrogridSimulator:
    """The plant of a scenario (a Scenario, a name in config/scenarios or a YAML path):
    its loads, the network (true filter parameters) and the DG frames, which turn with the
    DGs' droop frequencies when the scenario has a ``network`` section."""
    if isinstance(scenario, (str, os.PathLike)):
        scenario = load_scenario(scenario)
    nominal = {g: d.nominal for g, d in scenario.dgs.items()}
    first = next(iter(nominal.values()))
    loads = []
    for spec in scenario.loads:
        # rated at its DG's terminal; a network bus: every DG of a network shares V_base, f_0
        rated = nominal.get(spec.bus, first)
        loads.append(make_load(spec, rated.v_peak, rated.omega_0))
    true_params = {g: d.true_params for g, d in scenario.dgs.items()}
    network = Network(true_params, loads, scenario.network)
    has_network = scenario.network is not None
    frames = DGFrames(
        network,
        scenario.f_0,
        scenario.T_s,
        scenario.network.pll if has_network else PLLSpec(),
        rotating=has_network,
    )
    return MicrogridSimulator(
        scenario, network, frames, seed, force_substep_loop=force_substep_loop
    )


class MicrogridSimulator:
    """The true plant of a scenario, advanced one sampling period per make_step().

    ``measure()`` gives each DG's sample in its own frame (``theta`` = its Park angle
    omega_0 t_k + delta_i); ``step(u, frequencies={dg: Hz})`` sets the DG frames' frequencies
    (only f_0 without a network section). Build it with :func:`make_simulator`.
    """

    def __init__(
        self,
        scenario: Scenario,
        network: Network,
        frames: DGFrames,
        seed: int = 0,
        *,
        force_substep_loop: bool = False,
    ):
        if network.dg_names != tuple(scenario.dgs):
            raise ValueError(
                f"network: DGs {list(network.dg_names)} are not the scenario's {list(scenario.dgs)}"
            )
        if frames.network is not network:
            raise ValueError("frames: built for another network")
        self.scenario = scenario
        self.seed = seed
        self.network = network
        self.frames = frames
        self.loads: list[LoadModel] = network.loads
        self.dg_names = network.dg_names
        self.bus_names = network.bus_names
        self.nominal_params: dict[str, DGParameters] = {
            g: d.nominal for g, d in scenario.dgs.items()
        }
        self.true_params: dict[str, DGParameters] = dict(network.dg_params)
        self.reference = {g: np.array(d.v_ref, dtype=float) for g, d in scenario.dgs.items()}
        self.T_s = scenario.T_s
        self.f_0 = scenario.f_0
        self.substeps = scenario.substeps
        self.h_fine = self.T_s / self.substeps
        self.n_steps = scenario.n_steps
        self.n_u = network.n_u
        self.u_max = {g: p.u_max for g, p in self.true_params.items()}
        self._force_loop = force_substep_loop
        self._plan_period()
        self._schedule_events()
        self._noise_scale = self._noise_scales()
        self._rng = np.random.default_rng(seed)
        self._noise_chunks: list[np.ndarray] = []
        limits = {g: d.limit_arrays() for g, d in scenario.dgs.items()}
        self.log = SimulationLog(network, frames, self.T_s, self.substeps, limits, self.n_steps)

        self.k = 0
        self._cfg: frozenset = frozenset()
        # last two CPL references per CPL (r_{i-2}, r_{i-1}) for the polynomial hold
        self._r_hist: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._apply_events(0, initial=True)
        z0, U0, harmonic_angles = network.initial_state(
            self._cfg,
            {g: complex(*self.reference[g]) for g in self.dg_names},
            {g: scenario.dgs[g].initial_state for g in self.dg_names},
        )
        self._z = z0
        self._U_prev = U0  # the command acting at t = 0 (steady-state input, or zero)
        self._meas_cache: tuple[int, dict] | None = None
        self._cfg_mats: dict[frozenset, tuple] = {}
        self._set_cfg_mats()
        self._precompute_configurations()
        frames.start(self._z, self._C_out, harmonic_angles)

    # ------------------------------------------------------------------------------
    def _plan_period(self) -> None:
        """Sub-steps of one sampling period: the fine grid plus each DG's delay instant,
        and per pattern of old / new commands the matrix selecting them."""
        Ts_ps = int(round(self.T_s * _PS))
        h_ps = int(round(self.h_fine * _PS))
        if h_ps * self.substeps != Ts_ps:
            raise ValueError("T_s / substeps must be a whole number of picoseconds")
        d_ps = [int(round(self.true_params[g].delay * _PS)) for g in self.dg_names]
        bounds = sorted(set(range(0, Ts_ps, h_ps)) | set(d_ps) | {Ts_ps})
        plan = []
        for a, b in zip(bounds[:-1], bounds[1:], strict=False):
            sel = tuple(a >= d for d in d_ps)
            plan.append(_Sub(a, (b - a) / _PS, sel, a // h_ps if a % h_ps == 0 else None))
        self._plan = tuple(plan)
        nu = self.n_u
        self._sel_mats = {}
        for sub in plan:
            if sub.sel not in self._sel_mats:
                S = np.zeros((nu, 2 * nu))
                for j, new in enumerate(sub.sel):
                    c = 2 * j + (nu if new else 0)
                    S[2 * j : 2 * j + 2, c : c + 2] = np.eye(2)
                self._sel_mats[sub.sel] = S

    def _schedule_events(self) -> None:
        """Load switchings on the fine grid, and the steps with one inside the period."""
        self._events: dict[int, list[tuple[LoadModel, bool]]] = {}
        for ld in self.loads:
            for t_ev, on in ((ld.t_on, True), (ld.t_off, False)):
                if t_ev is None:
                    continue
                gi = grid_index(t_ev, self.h_fine)
                self._events.setdefault(gi, []).append((ld, on))
        self._inner_event_steps = {
            gi // self.substeps for gi in self._events if gi % self.substeps != 0
        }

    def _noise_scales(self) -> np.ndarray:
        """Standard deviation of the measurement noise per measured channel."""
        noise = self.scenario.measurement_noise
        std = math.sqrt(noise.variance)
        scale = []
        for g in self.dg_names:
            p = self.nominal_params[g]
            if noise.unit == "pu":
                scale += [p.v_peak] * 2 + [p.i_peak] * 4
            else:
                scale += [1.0] * 6
        return std * np.array(scale)

    def _noise_row(self, k: int) -> np.ndarray:
        c = k // _NOISE_CHUNK
        while len(self._noise_chunks) <= c:  # drawn in order: deterministic for the seed
            self._noise_chunks.append(
                self._rng.standard_normal((_NOISE_CHUNK, self._noise_scale.size))
                * self._noise_scale
            )
        return self._noise_chunks[c][k % _NOISE_CHUNK]

    def _apply_events(self, gi: int, initial=False) -> bool:
        acts = self._events.get(gi)
        if not acts:
            return False
        cfg = set(self._cfg)
        t = gi * self.h_fine
        for ld, on in acts:
            if on:
                cfg.add(ld.name)
                self._r_hist.pop(ld.name, None)
            else:
                cfg.discard(ld.name)
                self._r_hist.pop(ld.name, None)
                if not initial:
                    for s in ld.reset_on_disconnect():
                        self._z[self.network.slices[f"{ld.name}.{s}"]] = 0.0
            self.log.events.append(
                (t, f"{ld.name} {'on' if on else 'off'} at {ld.bus} ({ld.describe()})")
            )
        self._cfg = frozenset(cfg)
        if not initial:
            self._set_cfg_mats()
        return True

    def _set_cfg_mats(self) -> None:
        """Bind the matrices of the current configuration (computed once per cfg)."""
        mats = self._cfg_mats.get(self._cfg)
        if mats is None:
            mats = self._build_cfg_mats(self._cfg)
            self._cfg_mats[self._cfg] = mats
        (self._C_out, self._subs, self._GU_all, self._cpl_idx, self._fast, self._cplfast) = mats

    def _precompute_configurations(self) -> None:
        """Build the matrices of every configuration the scenario's timeline visits."""
        cfg = set(self._cfg)
        for gi in sorted(self._events):
            for ld, on in self._events[gi]:
                (cfg.add if on else cfg.discard)(ld.name)
            key = frozenset(cfg)
            if key not in self._cfg_mats:
                self._cfg_mats[key] = self._build_cfg_mats(key)

    def _sub_step_maps(self, cfg: frozenset, Gr_cols: list[int]) -> list[tuple]:
        """Per sub-step: (Phi, input map, coefficients of r_i, r_{i-1}, r_{i-2})."""
        net, plan = self.network, self._plan
        subs = []
        for i, sub in enumerate(plan):
            blk = net.discrete(cfg, sub.length, input_moments=self.frames.rotating)
            # quadratic through r_{i-2}, r_{i-1}, r_i at -(a+b), -a, 0 (Newton form):
            # r(s) = r_i + s (f1 + a f2) + s^2 f2, f1 = (r_i - r_{i-1})/a,
            # f2 = (f1 - (r_{i-1} - r_{i-2})/b)/(a + b); sub-step 0 uses the previous period's
            a, b = plan[i - 1].length, plan[i - 2].length
            G0, G1, G2 = (
                blk.Gamma_r[:, Gr_cols],
                blk.Gamma_r1[:, Gr_cols],
                blk.Gamma_r2[:, Gr_cols],
            )
            # coefficients of (r_i, r_{i-1}, r_{i-2}) in the sub-step's contribution
            Hf2 = G1 * a + G2  # multiplies f2
            c_i = G0 + G1 / a + Hf2 / (a * (a + b))
            c_im1 = -G1 / a - Hf2 / (a * (a + b)) - Hf2 / (b * (a + b))
            c_im2 = Hf2 / (b * (a + b))
            U_map = self.frames.sub_input_map(blk, sub.start_ps / _PS, self._sel_mats[sub.sel])
            subs.append((blk.Phi, U_map, c_i, c_im1, c_im2))
        return subs

    def _build_cfg_mats(self, cfg: frozenset):
        """Sub-step maps and the composed one-period maps for configuration cfg.

        fast:    [z_next; fine outputs (substeps x n_out)] = fast @ [z; W] (W: the period's
                 input vector, frames.period_inputs) when no constant-power load is connected.
        cplfast: the same linear map plus, per sub-step i, the CPL bus voltages at its start;
                 and the maps of the CPL references R = [r_prev, r_0, ..., r_last] onto those
                 voltages (strictly causal), z_next and the fine outputs. The references are
                 then found by a short recursion over the sub-steps (_step_cpl).
        """
        net = self.network
        _, _, _, C_out = net.continuous(cfg)
        plan = self._plan
        nsub = len(plan)
        cpl = [ld for ld in net.nonlinear_loads if ld.name in cfg]
        cpl_idx = [(ld, net.slices[f"{ld.bus}.v"].start, net.r_slices[ld.name]) for ld in cpl]
        Gr_cols = [rs.start + q for (_ld, _iv, rs) in cpl_idx for q in (0, 1)]
        subs = self._sub_step_maps(cfg, Gr_cols)
        GU_all = np.vstack([s[1] for s in subs])  # (n_subs*n, width of W)
        n, nw, ns = net.n, self.frames.input_width(), self.substeps
        nrc = 2 * len(cpl)
        S = np.hstack([np.eye(n), np.zeros((n, nw))])
        Sr = np.zeros((n, (nsub + 2) * nrc))  # R = [r_{-2}, r_{-1}, r_0, ..., r_{nsub-1}]
        fine_rows = [None] * ns
        fine_r = [None] * ns
        Cv = np.zeros((nrc, n))
        for c, (_ld, iv, _rs) in enumerate(cpl_idx):
            Cv[2 * c : 2 * c + 2, iv : iv + 2] = np.eye(2)
        v_lin, v_r = [], []
        for i, ((Phi, GU, c_i, c_im1, c_im2), sub) in enumerate(zip(subs, plan, strict=True)):
            if sub.grid_j is not None:
                fine_rows[sub.grid_j] = C_out @ S
                fine_r[sub.grid_j] = C_out @ Sr
            if nrc:
                v_lin.append(Cv @ S)
                v_r.append(np.ascontiguousarray((Cv @ Sr)[:, : (i + 2) * nrc]))
            S = Phi @ S
            S[:, n:] += GU
            if nrc:
                Sr = Phi @ Sr
                Sr[:, (i + 2) * nrc : (i + 3) * nrc] += c_i
                Sr[:, (i + 1) * nrc : (i + 2) * nrc] += c_im1
                Sr[:, i * nrc : (i + 1) * nrc] += c_im2
        fast = cplfast = None
        if not cpl:
            fast = np.vstack([S] + fine_rows)
        else:
            lin = np.vstack([S] + fine_rows + v_lin)
            rmap = np.vstack([Sr] + fine_r)
            cplfast = (lin, rmap, v_r, nrc)
        return (C_out, subs, GU_all, cpl_idx, fast, cplfast)

    # ------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self.k * self.T_s

    @property
    def done(self) -> bool:
        return self.k >= self.n_steps

    @property
    def frequencies(self) -> dict[str, float]:
        """Frequency [Hz] of each DG's frame (the last one set; f_0 initially)."""
        return {g: float(self.frames.freq[j]) for j, g in enumerate(self.dg_names)}

    @property
    def delta(self) -> dict[str, float]:
        """Angle [rad] of each DG's frame against omega_0 t at t_k."""
        return {g: float(self.frames.delta[j]) for j, g in enumerate(self.dg_names)}

    def outputs(self) -> np.ndarray:
        """True outputs now: per DG [v_d, v_q, i_fd, i_fq, i_od, i_oq] in its own frame,
        then per network bus [v_d, v_q] in the common frame (copy)."""
        y = self._C_out @ self._z
        y[: self.network.n_out_dg] = self.frames.to_own(y)
        return y

    def state(self, dg: str) -> np.ndarray:
        """True [v_d, v_q, i_fd, i_fq] of a DG at t_k (its own frame)."""
        j = self.dg_names.index(dg)
        return self.outputs()[N_OUT_PER_DG * j : N_OUT_PER_DG * j + 4]

    def bus_voltage(self, bus: str) -> np.ndarray:
        """True dq voltage of a network bus at t_k (common frame)."""
        o = self.network.bus_out_index(bus)
        return (self._C_out @ self._z)[o : o + 2]

    @property
    def u_prev(self) -> dict[str, np.ndarray]:
        """The applied command acting at t_k (until t_k + delay)."""
        return {g: self._U_prev[2 * j : 2 * j + 2].copy() for j, g in enumerate(self.dg_names)}

    def measure(self) -> dict[str, Measurement]:
        """Noisy measurement at t_k (same k -> same sample; deterministic for the seed)."""
        c = self._meas_cache
        if c is not None and c[0] == self.k:
            return c[1]
        y = self.frames.to_own(self._C_out @ self._z) + self._noise_row(self.k)
        t = self.t
        out = {}
        for j, g in enumerate(self.dg_names):
            o = N_OUT_PER_DG * j
            parts = [y[o : o + 2].copy(), y[o + 2 : o + 4].copy(), y[o + 4 : o + 6].copy()]
            for p in parts:
                p.flags.writeable = False
            theta = self.frames.park_angle(j, t)
            out[g] = Measurement(self.k, t, parts[0], parts[1], parts[2], theta)
        self._meas_cache = (self.k, out)
        return out

    def _take_commands(self, u: dict) -> tuple[list[float], np.ndarray, list[bool]]:
        """Validate the commands; saturate each to |u| <= u_max. Returns the stacked
        commanded and applied inputs [u_d, u_q] per DG and the saturated flags."""
        cmd: list[float] = []
        applied: list[float] = []
        sat: list[bool] = []
        for g in self.dg_names:
            try:
                ug = u[g]
            except KeyError:
                raise ValueError(
                    f"make_step(): missing command for {g!r}; need {list(self.dg_names)}"
                ) from None
            ud, uq = float(ug[0]), float(ug[1])
            if not (math.isfinite(ud) and math.isfinite(uq)) or len(ug) != 2:
                raise ValueError(
                    f"make_step(): command for {g!r} must be 2 finite numbers, got {ug!r}"
                )
            cmd += (ud, uq)
            mag = math.hypot(ud, uq)
            umax = self.u_max[g]
            sat.append(mag > umax)
            if mag > umax:
                f = umax / mag
                ud *= f
                uq *= f
            applied += (ud, uq)
        return cmd, np.array(applied), sat

    def make_step(self, u: dict, frequencies: dict | None = None) -> None:
        """Apply the commands u[dg] (own-frame dq inverter voltage, V) computed at k, with
        each DG's frame at ``frequencies[dg]`` Hz over [t_k, t_k+1) (missing DGs keep their
        last frequency; only f_0 without a network section); advance to k+1."""
        k = self.k
        U_cmd, U_new, saturated = self._take_commands(u)
        frames = self.frames
        frames.begin_period(frequencies)
        y = self._C_out @ self._z
        own = frames.to_own(y)
        measured = own + self._noise_row(k)
        self.log.record_sample(k, y, own, measured, U_cmd, U_new, saturated, frames)

        W = frames.period_inputs(self._U_prev, U_new)
        fine = self.log.fine_block(k)
        fast_ok = k not in self._inner_event_steps and not self._force_loop
        if fast_ok and self._fast is not None:
            out = self._fast @ np.concatenate([self._z, W])
            n = self.network.n
            self._z = out[:n]
            fine[:] = out[n:].reshape(self.substeps, -1)
        elif fast_ok:
            self._step_cpl(W, fine)
        else:
            self._step_loop(k, W, fine)
        self._U_prev = U_new
        frames.end_period()
        self.k = k + 1
        self.log.n = self.k
        self._apply_events((k + 1) * self.substeps)
        frames.update_references(self._z, self._C_out)

    def _step_cpl(self, W: np.ndarray, fine: np.ndarray) -> None:
        """One period with constant-power loads: linear part in one product, then the
        recursion for the CPL references (2 numbers per CPL and sub-step)."""
        lin_m, rmap, v_r, nrc = self._cplfast
        n = self.network.n
        ns = self.substeps
        no = self.network.n_out
        lin = lin_m @ np.concatenate([self._z, W])
        nfine = n + ns * no
        vlin = lin[nfine:]
        nsub = len(v_r)
        R = np.zeros((nsub + 2) * nrc)
        cpls = self._cpl_idx
        hist = self._r_hist
        fresh = []
        for c, (ld, _iv, _rs) in enumerate(cpls):
            h = hist.get(ld.name)
            if h is None:
                fresh.append(c)
            else:
                R[2 * c : 2 * c + 2] = h[0]
                R[nrc + 2 * c : nrc + 2 * c + 2] = h[1]
        for i in range(nsub):
            a = i * nrc
            v = vlin[a : a + nrc]
            if i:
                v = v + v_r[i] @ R[: a + 2 * nrc]
            vl = v.tolist()
            o = a + 2 * nrc
            for c, (ld, _iv, _rs) in enumerate(cpls):
                R[o + 2 * c : o + 2 * c + 2] = ld.nonlinear_ref(vl[2 * c], vl[2 * c + 1])
            if i == 0:
                for c in fresh:  # just connected: constant history (no slope, no curvature)
                    R[2 * c : 2 * c + 2] = R[o + 2 * c : o + 2 * c + 2]
                    R[nrc + 2 * c : nrc + 2 * c + 2] = R[o + 2 * c : o + 2 * c + 2]
        e = nsub * nrc
        for c, (ld, _iv, _rs) in enumerate(cpls):
            hist[ld.name] = (
                R[e + 2 * c : e + 2 * c + 2].copy(),
                R[e + nrc + 2 * c : e + nrc + 2 * c + 2].copy(),
            )
        out = rmap @ R
        out += lin[:nfine]
        self._z = out[:n]
        fine[:] = out[n:].reshape(ns, -1)

    def _step_loop(self, k: int, W: np.ndarray, fine: np.ndarray) -> None:
        """Generic sub-step loop (load switching inside the period, or forced for tests)."""
        z = self._z
        n = self.network.n
        bu = (self._GU_all @ W).reshape(-1, n)
        base = k * self.substeps
        hist = self._r_hist
        for idx, sub in enumerate(self._plan):
            j = sub.grid_j
            if j is not None:
                if j > 0 and base + j in self._events:
                    self._z = z
                    self._apply_events(base + j)
                    z = self._z
                    bu = (self._GU_all @ W).reshape(-1, n)
                fine[j] = self._C_out @ z
            Phi, _, c_i, c_im1, c_im2 = self._subs[idx]
            znew = Phi @ z
            znew += bu[idx]
            for c, (ld, iv, _rs) in enumerate(self._cpl_idx):
                r = np.array(ld.nonlinear_ref(float(z[iv]), float(z[iv + 1])))
                h = hist.get(ld.name) or (r, r)
                sl = slice(2 * c, 2 * c + 2)
                znew += c_i[:, sl] @ r + c_im1[:, sl] @ h[1] + c_im2[:, sl] @ h[0]
                hist[ld.name] = (h[1], r)
            z = znew
        self._z = z
