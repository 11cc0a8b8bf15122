"""Microgrid plant simulator: the true plant the controllers act on (do-mpc-like step API).

    sim = MicrogridSimulator(load_scenario("single-dg-harmonic"), seed=0)
    while not sim.done:
        m = sim.measure()["dg1"]          # noisy sample at t_k (repeatable for the same k)
        sim.step({"dg1": u})              # u computed from m; applied after the delay

Integration (see docs/plant.md): the LC filters and all load states form one LTI system
(network.py); each sampling period T_s is split into ``substeps`` uniform fine steps
(T_s/10 = 25 us by default) plus the delay instant of each DG (202 us), and every sub-step is
integrated exactly by a precomputed matrix exponential with the inverter voltage held in
dq (the modulator rotates it with the frame: an average inverter model, no PWM). Harmonic
currents are exosystem states, so they are exact too; only the constant-power load's
current reference is approximated: evaluated at each sub-step start and extrapolated over
the sub-step by the quadratic through its last three values (third order in the 25 us
sub-step). When no constant-power load is connected and no load switches inside the
period, the whole period, including the fine samples, is one precomputed matrix product.

Timing convention: the command u_k passed to step() at sample k takes effect at
t_k + delay; on [t_k, t_k + delay) the previous applied command still acts. The state at a
switching instant is the one after the switching (right-continuous): a load switched on at
t_k is seen in the sample at k.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.signals import Measurement
from lrmpc_ros.common.timegrid import grid_index
from plant_sim_node.loads import LoadModel, make_load
from plant_sim_node.network import N_OUT_PER_DG, Network
from plant_sim_node.scenario import Scenario, load_scenario
from plant_sim_node.transforms import inv_park

_PS = 1e12  # time keys in picoseconds (integers) so that grid arithmetic is exact
_NOISE_CHUNK = 4096


@dataclass(frozen=True)
class _Sub:
    start_ps: int
    length: float
    sel: tuple[bool, ...]  # per DG: the new command is active on this sub-step
    grid_j: int | None  # index on the uniform fine grid, or None (delay instant)


class SimulationLog:
    """Arrays of a run, trimmed to the steps done (views; copy before modifying).

    Per step k (length K): ``t``, ``x[dg]`` (K, 4) true state at t_k, ``i_o[dg]`` (K, 2) true
    load current, ``measured[dg]`` (K, 6) noisy [v_d, v_q, i_fd, i_fq, i_od, i_oq],
    ``u_cmd[dg]`` / ``u_applied[dg]`` (K, 2) commanded and (after saturation) applied
    command, ``saturated[dg]`` (K,) bool.
    Fine grid (K * substeps samples, uniform at fs_fine): ``t_fine``, ``v_dq_fine[dg]``,
    ``i_f_dq_fine[dg]``, ``i_o_dq_fine[dg]`` (n, 2), and abc waveforms ``v_abc[dg]``,
    ``i_f_abc[dg]``, ``i_o_abc[dg]`` (3, n).
    ``events``: [(t, description)], ``saturation_count[dg]``.
    """

    def __init__(self, sim: MicrogridSimulator):
        self._sim = sim
        self.events: list[tuple[float, str]] = []
        self.T_s = sim.T_s
        self.h_fine = sim.h_fine
        self.fs_fine = 1.0 / sim.h_fine
        self.f_0 = sim.f_0
        self.omega = sim.network.omega
        self.dg_names = sim.dg_names
        self.saturation_count = dict.fromkeys(sim.dg_names, 0)
        self._abc_cache: dict = {}

    # ---- per step -------------------------------------------------------------
    @property
    def n(self) -> int:
        return self._sim.k

    @property
    def k(self) -> np.ndarray:
        return np.arange(self.n)

    @property
    def t(self) -> np.ndarray:
        return self._sim._t_buf[: self.n]

    def _per_dg(self, buf, lo, hi, width=N_OUT_PER_DG):
        K = self.n
        return {g: buf[:K, width * j + lo : width * j + hi] for j, g in enumerate(self.dg_names)}

    @property
    def x(self):
        return self._per_dg(self._sim._y_buf, 0, 4)

    @property
    def x_true(self):
        """Alias of x."""
        return self.x

    @property
    def i_o(self):
        return self._per_dg(self._sim._y_buf, 4, 6)

    @property
    def p(self):
        """True instantaneous active power [W] at t_k per DG: 1.5 (v_d i_od + v_q i_oq)."""
        return {g: 1.5 * np.sum(x[:, :2] * self.i_o[g], axis=1) for g, x in self.x.items()}

    @property
    def q(self):
        """True instantaneous reactive power [var] at t_k per DG: 1.5 (v_q i_od - v_d i_oq)."""
        out = {}
        for g, x in self.x.items():
            io = self.i_o[g]
            out[g] = 1.5 * (x[:, 1] * io[:, 0] - x[:, 0] * io[:, 1])
        return out

    @property
    def violation(self):
        """Per step: the true state [v_d, v_q, i_fd, i_fq] is outside the DG's limits."""
        out = {}
        for g, x in self.x.items():
            lo, hi = self._sim._limits[g]
            out[g] = np.any((x < lo) | (x > hi), axis=1)
        return out

    @property
    def violation_count(self) -> dict[str, int]:
        return {g: int(np.sum(v)) for g, v in self.violation.items()}

    @property
    def measured(self):
        return self._per_dg(self._sim._m_buf, 0, 6)

    @property
    def u_cmd(self):
        return self._per_dg(self._sim._ucmd_buf, 0, 2, width=2)

    @property
    def u_applied(self):
        return self._per_dg(self._sim._uapp_buf, 0, 2, width=2)

    @property
    def saturated(self):
        K = self.n
        return {g: self._sim._sat_buf[:K, j] for j, g in enumerate(self.dg_names)}

    # ---- fine grid --------------------------------------------------------------
    @property
    def n_fine(self) -> int:
        return self.n * self._sim.substeps

    @property
    def t_fine(self) -> np.ndarray:
        return np.arange(self.n_fine) * self.h_fine

    def _fine(self, lo, hi):
        nf = self.n_fine
        buf = self._sim._fine_buf
        return {
            g: buf[:nf, N_OUT_PER_DG * j + lo : N_OUT_PER_DG * j + hi]
            for j, g in enumerate(self.dg_names)
        }

    def abc_source_fine(self, lo: int) -> dict:
        """The fine dq data (channels lo, lo+1: 0 = v, 2 = i_f, 4 = i_o) from which the abc
        waveforms are computed with theta = omega_0 t (the common frame)."""
        return self._fine(lo, lo + 2)

    @property
    def v_dq_fine(self):
        return self._fine(0, 2)

    @property
    def i_f_dq_fine(self):
        return self._fine(2, 4)

    @property
    def i_o_dq_fine(self):
        return self._fine(4, 6)

    def _abc(self, lo):
        nf = self.n_fine
        key = (lo, nf)
        hit = self._abc_cache.get(key)
        if hit is None:
            theta = self.omega * self.t_fine
            hit = {g: inv_park(d[:, 0], d[:, 1], theta) for g, d in self._fine(lo, lo + 2).items()}
            self._abc_cache = {k: v for k, v in self._abc_cache.items() if k[1] == nf}
            self._abc_cache[key] = hit
        return hit

    @property
    def v_abc(self):
        return self._abc(0)

    @property
    def i_f_abc(self):
        return self._abc(2)

    @property
    def i_o_abc(self):
        return self._abc(4)

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Flat dict of copies (e.g. for np.savez): keys like 'dg1/x', 'dg1/v_abc'."""
        out = {"t": self.t.copy(), "t_fine": self.t_fine}
        for name in (
            "x",
            "i_o",
            "measured",
            "u_cmd",
            "u_applied",
            "saturated",
            "v_dq_fine",
            "i_f_dq_fine",
            "i_o_dq_fine",
            "v_abc",
            "i_o_abc",
        ):
            for g, arr in getattr(self, name).items():
                out[f"{g}/{name}"] = np.array(arr)
        out["events_t"] = np.array([e[0] for e in self.events])
        out["events"] = np.array([e[1] for e in self.events])
        return out


class MicrogridSimulator:
    """The true plant of a scenario, advanced one sampling period per step().

    A scenario with a ``network`` section (lines, buses, per-DG frequencies) gives a
    :class:`plant_sim_node.grid_simulator.GridSimulator`, the same API plus frequencies.
    """

    _log_class = None  # SimulationLog (set below the class); GridLog for networks

    def __new__(cls, scenario=None, *args, **kwargs):
        if cls is MicrogridSimulator:
            sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
            if getattr(sc, "network", None) is not None:
                from plant_sim_node.grid_simulator import GridSimulator

                return super().__new__(GridSimulator)
        return super().__new__(cls)

    def __init__(self, scenario: Scenario | str, seed: int = 0, *, force_substep_loop=False):
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        self.scenario = scenario
        self.seed = seed
        self.dg_names = tuple(scenario.dgs)
        self.nominal_params: dict[str, DGParameters] = {
            g: d.nominal for g, d in scenario.dgs.items()
        }
        self.true_params: dict[str, DGParameters] = {
            g: d.true_params for g, d in scenario.dgs.items()
        }
        self.reference = {g: np.array(d.v_ref, dtype=float) for g, d in scenario.dgs.items()}
        self.T_s = scenario.T_s
        self.f_0 = scenario.f_0
        self.substeps = scenario.substeps
        self.h_fine = self.T_s / self.substeps
        self.n_steps = scenario.n_steps
        self.u_max = {g: p.u_max for g, p in self.true_params.items()}
        self._limits = {g: d.limit_arrays() for g, d in scenario.dgs.items()}
        self._force_loop = force_substep_loop

        self._build_network()
        net = self.network
        self.n_u = net.n_u
        self._n_w = self._input_width()  # columns of the per-period input vector
        self._nu_dg = len(self.dg_names)

        # --- sub-step plan of one sampling period -------------------------------------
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

        # --- events on the fine grid --------------------------------------------------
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

        # --- noise --------------------------------------------------------------------
        noise = scenario.measurement_noise
        std = math.sqrt(noise.variance)
        scale = []
        for g in self.dg_names:
            p = self.nominal_params[g]
            if noise.unit == "pu":
                scale += [p.v_peak] * 2 + [p.i_peak] * 4
            else:
                scale += [1.0] * 6
        self._noise_scale = std * np.array(scale)
        self._rng = np.random.default_rng(seed)
        self._noise_chunks: list[np.ndarray] = []

        # --- buffers --------------------------------------------------------------------
        self._cap = 0
        self._alloc(max(self.n_steps, 1))
        self.log = self._log_class(self)

        # --- initial state --------------------------------------------------------------
        self.k = 0
        self._cfg: frozenset = frozenset()
        # last two CPL references per CPL (r_{i-2}, r_{i-1}) for the polynomial hold
        self._r_hist: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._apply_events(0, initial=True)
        z0, U0 = self._initial_state()
        self._z = z0
        self._U_prev = U0  # the command acting at t = 0 (steady-state input, or zero)
        self._meas_cache: tuple[int, dict] | None = None
        self._cfg_mats: dict[frozenset, tuple] = {}
        self._set_cfg_mats()
        self._precompute_configurations()

    # ------------------------------------------------------------------------------
    def _build_network(self) -> None:
        """Load models and the linear network (hook: GridSimulator builds a GridNetwork)."""
        self.loads: list[LoadModel] = [
            make_load(ld, self.nominal_params[ld.bus].v_peak, self.nominal_params[ld.bus].omega_0)
            for ld in self.scenario.loads
        ]
        self._load_by_name = {ld.name: ld for ld in self.loads}
        self.network = Network(self.true_params, self.loads)

    def _initial_state(self):
        sc = self.scenario
        return self.network.initial_state(
            self._cfg,
            {g: complex(*self.reference[g]) for g in self.dg_names},
            {g: sc.dgs[g].initial_state for g in self.dg_names},
        )

    def _input_width(self) -> int:
        """Size of the per-period input vector: [u_{k-1}; u_k]."""
        return 2 * self.n_u

    def _sub_input_map(self, blk, sub: _Sub) -> np.ndarray:
        """Map of the period's input vector onto one sub-step's state increment."""
        return blk.Gamma_U @ self._sel_mats[sub.sel]

    def _alloc(self, cap: int) -> None:
        net = self.network
        no, nu, ns = net.n_out, self.n_u, self.substeps
        new = {
            "_t_buf": np.zeros(cap),
            "_y_buf": np.zeros((cap, no)),
            "_m_buf": np.zeros((cap, no)),
            "_ucmd_buf": np.zeros((cap, nu)),
            "_uapp_buf": np.zeros((cap, nu)),
            "_sat_buf": np.zeros((cap, self._nu_dg), dtype=bool),
            "_fine_buf": np.zeros((cap * ns, no)),
        }
        for name, arr in new.items():
            if self._cap:
                old = getattr(self, name)
                arr[: old.shape[0]] = old
            setattr(self, name, arr)
        self._cap = cap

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

    def _build_cfg_mats(self, cfg: frozenset):
        """Sub-step maps and the composed one-period maps for configuration cfg.

        fast:    [z_next; fine outputs (substeps x n_out)] = fast @ [z; U_prev; U_new]
                 (no constant-power load connected).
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
        subs = []
        for i, sub in enumerate(plan):
            blk = net.discrete(cfg, sub.length)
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
            subs.append((blk.Phi, self._sub_input_map(blk, sub), c_i, c_im1, c_im2))
        GU_all = np.vstack([s[1] for s in subs])  # (n_subs*n, 2 n_u)
        n, nu2, ns = net.n, self._n_w, self.substeps
        nrc = 2 * len(cpl)
        S = np.hstack([np.eye(n), np.zeros((n, nu2))])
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

    def outputs(self) -> np.ndarray:
        """True outputs now: per DG [v_d, v_q, i_fd, i_fq, i_od, i_oq] (copy)."""
        return self._C_out @ self._z

    def state(self, dg: str) -> np.ndarray:
        """True [v_d, v_q, i_fd, i_fq] of a DG at t_k."""
        j = self.dg_names.index(dg)
        return self.outputs()[N_OUT_PER_DG * j : N_OUT_PER_DG * j + 4]

    @property
    def u_prev(self) -> dict[str, np.ndarray]:
        """The applied command acting at t_k (until t_k + delay)."""
        return {g: self._U_prev[2 * j : 2 * j + 2].copy() for j, g in enumerate(self.dg_names)}

    def measure(self) -> dict[str, Measurement]:
        """Noisy measurement at t_k (same k -> same sample; deterministic for the seed)."""
        c = self._meas_cache
        if c is not None and c[0] == self.k:
            return c[1]
        y = self._C_out @ self._z + self._noise_row(self.k)
        t = self.t
        theta = math.fmod(self.network.omega * t, 2.0 * math.pi)
        out = {}
        for j, g in enumerate(self.dg_names):
            o = N_OUT_PER_DG * j
            parts = [y[o : o + 2].copy(), y[o + 2 : o + 4].copy(), y[o + 4 : o + 6].copy()]
            for p in parts:
                p.flags.writeable = False
            out[g] = Measurement(self.k, t, parts[0], parts[1], parts[2], theta)
        self._meas_cache = (self.k, out)
        return out

    def _take_commands(self, u: dict, k: int) -> np.ndarray:
        """Validate step k's commands, record them, saturate each to |u| <= u_max (counted);
        returns the stacked applied inputs [u_d, u_q] per DG."""
        U_new = np.empty(self.n_u)
        sat = self._sat_buf[k]
        for j, g in enumerate(self.dg_names):
            try:
                ug = u[g]
            except KeyError:
                raise ValueError(
                    f"step(): missing command for {g!r}; need {list(self.dg_names)}"
                ) from None
            ud, uq = float(ug[0]), float(ug[1])
            if not (math.isfinite(ud) and math.isfinite(uq)) or len(ug) != 2:
                raise ValueError(f"step(): command for {g!r} must be 2 finite numbers, got {ug!r}")
            self._ucmd_buf[k, 2 * j] = ud
            self._ucmd_buf[k, 2 * j + 1] = uq
            mag = math.hypot(ud, uq)
            umax = self.u_max[g]
            if mag > umax:
                f = umax / mag
                ud *= f
                uq *= f
                sat[j] = True
                self.log.saturation_count[g] += 1
            U_new[2 * j] = ud
            U_new[2 * j + 1] = uq
        return U_new

    def step(self, u: dict, frequencies: dict | None = None) -> None:
        """Apply the commands u[dg] (dq inverter voltage, V) computed at k; advance to k+1.

        ``frequencies`` ({dg: Hz}) needs a scenario with a ``network`` section (GridSimulator);
        here only f_0 itself is accepted (the frames rotate at omega_0)."""
        if frequencies:
            for g, f in frequencies.items():
                if f != self.f_0:
                    raise ValueError(
                        f"step(): frequency {f!r} for {g!r}: DG frequencies other than f_0 "
                        "need a scenario with a 'network' section"
                    )
        k = self.k
        if k >= self._cap:
            self._alloc(2 * self._cap)
        U_new = self._take_commands(u, k)
        self._uapp_buf[k] = U_new

        # record the sample at t_k (true and as measured)
        y = self._C_out @ self._z
        self._t_buf[k] = k * self.T_s
        self._y_buf[k] = y
        self._m_buf[k] = y + self._noise_row(k)

        U2 = np.concatenate([self._U_prev, U_new])
        ns = self.substeps
        row = k * ns
        fast_ok = k not in self._inner_event_steps and not self._force_loop
        if fast_ok and self._fast is not None:
            zu = np.concatenate([self._z, U2])
            out = self._fast @ zu
            n = self.network.n
            self._z = out[:n]
            self._fine_buf[row : row + ns] = out[n:].reshape(ns, -1)
        elif fast_ok:
            self._step_cpl(U2, row)
        else:
            self._step_loop(k, U2, row)
        self._U_prev = U_new
        self.k = k + 1
        self._apply_events((k + 1) * ns)

    def _step_cpl(self, U2: np.ndarray, row: int) -> None:
        """One period with constant-power loads: linear part in one product, then the
        recursion for the CPL references (2 numbers per CPL and sub-step)."""
        lin_m, rmap, v_r, nrc = self._cplfast
        n = self.network.n
        ns = self.substeps
        no = self.network.n_out
        lin = lin_m @ np.concatenate([self._z, U2])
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
        self._fine_buf[row : row + ns] = out[n:].reshape(ns, -1)

    def _step_loop(self, k: int, U2: np.ndarray, row: int) -> None:
        """Generic sub-step loop (load switching inside the period, or forced for tests)."""
        z = self._z
        n = self.network.n
        bu = (self._GU_all @ U2).reshape(-1, n)
        fine = self._fine_buf
        base = k * self.substeps
        hist = self._r_hist
        for idx, sub in enumerate(self._plan):
            j = sub.grid_j
            if j is not None:
                if j > 0 and base + j in self._events:
                    self._z = z
                    self._apply_events(base + j)
                    z = self._z
                    bu = (self._GU_all @ U2).reshape(-1, n)
                fine[row + j] = self._C_out @ z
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


MicrogridSimulator._log_class = SimulationLog
