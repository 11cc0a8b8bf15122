"""MicrogridSimulator for N DGs on a network, each DG in its own rotating (droop) frame.

    sim = MicrogridSimulator("two-dg-droop")          # a GridSimulator (the scenario has a network)
    m = sim.measure()                                 # per DG, in the DG's own frame
    sim.step({"dg1": u1, "dg2": u2}, frequencies={"dg1": 59.8, "dg2": 59.8})

The linear part (filters, lines, bus capacitors, loads) is LTI in a common frame rotating at
omega_0 (grid.py). What is time varying is only the rotation between each DG's own frame and
the common one, delta_i(t) = theta_i - omega_0 t:

* the frequency f_i given to step() at k acts over [t_k, t_k+1) (held; delta_i is integrated
  exactly: delta_{k+1} = delta_k + 2 pi (f_i - f_0) T_s). It acts from t_k, the voltage
  command from t_k + delay; the droop changes f by ~1e-4 Hz per step, so the 202 us of
  difference is ~1e-7 rad.
* over the period the held dq command is rotated continuously: U^c(t) = R(delta_k) R(dw tau) u,
  with R(dw tau) = I + dw tau J - (dw tau)^2/2 I + O((dw tau)^3); the polynomial inputs are
  integrated exactly (moments of grid.py), so the one-period map stays a fixed matrix times
  [z; R u; dw J R u; -dw^2/2 R u] (old and new command): the fast paths of the single-DG
  simulator are kept. The truncation error is (dw T_s)^3/6: 8e-11 at 0.5 Hz.
* measurements (and log.x, log.i_o, the dq fine-grid data) are rotated into each DG's frame
  with delta_i at their instant; abc waveforms are frame independent (common frame, omega_0 t).
* harmonic loads are referred to their bus voltage's angle: at a DG terminal the DG's frame
  angle delta_i, at a network bus the angle of that bus' SRF-PLL (10 Hz, also the logged bus
  frequency). The exosystems run at exactly n omega_0 in the common frame; at every sample
  instant they are rotated to follow the reference angle (evaluated half a period ahead:
  phase error within +-h dw T_s/2, 1.6e-3 rad for the 13th at 1 rad/s).
* the constant-power load's current lag acts in the common frame; its reference
  (P - jQ) v/(1.5 |v|^2) is frame independent and is scaled by (1 + j dw tau) with dw the
  speed of its bus (DG frequency or PLL) so that the steady state draws exactly P, Q; the
  transient differs from a lag in the bus-synchronous frame by O(dw tau) ~ 2e-3.
"""

from __future__ import annotations

import math

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.common.signals import Measurement
from plant_sim_node.grid import GridNetwork, rot
from plant_sim_node.loads import ConstantPowerLoad, HarmonicLoad, make_load
from plant_sim_node.network import N_OUT_PER_DG
from plant_sim_node.simulator import _PS, MicrogridSimulator, SimulationLog
from plant_sim_node.transforms import inv_park

TWO_PI = 2.0 * math.pi
_JSIGN = np.array([-1.0, 1.0])


def _rotate_pairs(data: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate dq pairs (..., 2) by angle (...) (positive: own -> common)."""
    c, s = np.cos(angle), np.sin(angle)
    d, q = data[..., 0], data[..., 1]
    out = np.empty(np.broadcast_shapes(data.shape, np.shape(angle) + (2,)))
    out[..., 0] = c * d - s * q
    out[..., 1] = s * d + c * q
    return out


class GridLog(SimulationLog):
    """SimulationLog of a network run: dq data in each DG's own frame, plus frequencies,
    powers and the network buses.

    Extra per step: ``frequency[dg]`` (K,) [Hz] acting over step k, ``delta[dg]`` (K,) angle
    of the DG's frame against omega_0 t at t_k, ``p[dg]``, ``q[dg]`` true instantaneous power;
    per network bus ``bus_v_dq[b]`` (K, 2) (common frame), ``bus_voltage[b]`` (K,) |v| [V, dq
    peak phase, 600 V side], ``bus_voltage_pu[b]``, ``bus_frequency[b]`` (K,) [Hz, PLL],
    ``bus_angle[b]`` (PLL angle); fine grid: ``bus_v_dq_fine[b]``, ``bus_v_abc[b]`` (3, n).
    """

    def __init__(self, sim):
        super().__init__(sim)
        self.bus_names = sim.network.bus_names
        self._own_cache: dict = {}

    @property
    def x(self):
        return self._per_dg(self._sim._yown_buf, 0, 4)

    @property
    def i_o(self):
        return self._per_dg(self._sim._yown_buf, 4, 6)

    @property
    def frequency(self):
        K = self.n
        return {g: self._sim._freq_buf[:K, j] for j, g in enumerate(self.dg_names)}

    @property
    def delta(self):
        K = self.n
        return {g: self._sim._delta_buf[:K, j] for j, g in enumerate(self.dg_names)}

    def _bus(self, buf, width=2):
        K = self.n
        return {b: buf[:K, width * i : width * i + width] for i, b in enumerate(self.bus_names)}

    @property
    def bus_v_dq(self):
        K = self.n
        o = self._sim.network.n_out_dg
        return {
            b: self._sim._y_buf[:K, o + 2 * i : o + 2 * i + 2] for i, b in enumerate(self.bus_names)
        }

    @property
    def bus_voltage(self):
        return {b: np.hypot(v[:, 0], v[:, 1]) for b, v in self.bus_v_dq.items()}

    @property
    def bus_voltage_pu(self):
        vr = self._sim.network.v_rated
        return {b: v / vr for b, v in self.bus_voltage.items()}

    @property
    def bus_frequency(self):
        return {b: a[:, 0] for b, a in self._bus(self._sim._pll_buf).items()}

    @property
    def bus_angle(self):
        K = self.n
        return {b: self._sim._pll_angle_buf[:K, i] for i, b in enumerate(self.bus_names)}

    # ---- fine grid --------------------------------------------------------------------
    def _fine_delta(self) -> np.ndarray:
        """delta of every DG on the fine grid (n_fine, N)."""
        K, ns = self.n, self._sim.substeps
        tau = np.arange(ns) * self.h_fine
        d = self._sim._delta_buf[:K, None, :] + self._sim._dw_buf[:K, None, :] * tau[None, :, None]
        return d.reshape(K * ns, -1)

    def _fine(self, lo, hi):
        nf = self.n_fine
        key = (lo, nf)
        hit = self._own_cache.get(key)
        if hit is None:
            buf = self._sim._fine_buf
            dl = self._fine_delta()
            hit = {}
            for j, g in enumerate(self.dg_names):
                o = N_OUT_PER_DG * j
                hit[g] = _rotate_pairs(buf[:nf, o + lo : o + hi], -dl[:, j])
            self._own_cache = {k: v for k, v in self._own_cache.items() if k[1] == nf}
            self._own_cache[key] = hit
        return hit

    def _common_fine(self, lo, hi):
        """Fine dq data in the common frame: the base log's view (``_fine`` is overridden
        here to rotate into each DG's own frame)."""
        return SimulationLog._fine(self, lo, hi)

    def abc_source_fine(self, lo: int) -> dict:
        return self._common_fine(lo, lo + 2)

    def _abc(self, lo):
        nf = self.n_fine
        key = (lo, nf)
        hit = self._abc_cache.get(key)
        if hit is None:
            theta = self.omega * self.t_fine
            hit = {
                g: inv_park(d[:, 0], d[:, 1], theta)
                for g, d in self._common_fine(lo, lo + 2).items()
            }
            self._abc_cache = {k: v for k, v in self._abc_cache.items() if k[1] == nf}
            self._abc_cache[key] = hit
        return hit

    @property
    def bus_v_dq_fine(self):
        nf = self.n_fine
        o = self._sim.network.n_out_dg
        return {
            b: self._sim._fine_buf[:nf, o + 2 * i : o + 2 * i + 2]
            for i, b in enumerate(self.bus_names)
        }

    @property
    def bus_v_abc(self):
        theta = self.omega * self.t_fine
        return {b: inv_park(d[:, 0], d[:, 1], theta) for b, d in self.bus_v_dq_fine.items()}

    def as_arrays(self) -> dict[str, np.ndarray]:
        out = super().as_arrays()
        for name in ("frequency", "delta", "p", "q"):
            for g, arr in getattr(self, name).items():
                out[f"{g}/{name}"] = np.array(arr)
        for name in ("bus_v_dq", "bus_voltage", "bus_frequency", "bus_v_abc"):
            for b, arr in getattr(self, name).items():
                out[f"{b}/{name}"] = np.array(arr)
        return out


class GridSimulator(MicrogridSimulator):
    """N DGs on a network (scenario ``network`` section), each in its own droop frame.

    Same API as MicrogridSimulator, plus ``step(u, frequencies={dg: Hz})``, ``frequencies``,
    ``delta`` and ``bus_names``; ``measure()`` gives each DG's sample in its own frame
    (``theta`` = its Park angle omega_0 t_k + delta_i), i_o is the DG's output current.
    """

    _log_class = GridLog

    def __init__(self, scenario, seed: int = 0, *, force_substep_loop=False):
        super().__init__(scenario, seed, force_substep_loop=force_substep_loop)
        net = self.network
        self.bus_names = net.bus_names
        # PLL of each network bus: angle, integral, speed deviation [rad/s]
        pll = self.scenario.network.pll if self.scenario.network is not None else None
        wn = TWO_PI * (pll.bandwidth_hz if pll else 10.0)
        self._pll_kp = 2.0 * (pll.zeta if pll else 0.7071) * wn
        self._pll_ki = wn * wn
        y = self._C_out @ self._z
        nb = len(self.bus_names)
        self._pll_phi = np.zeros(nb)
        self._pll_int = np.zeros(nb)
        self._pll_dw = np.zeros(nb)
        for i, b in enumerate(self.bus_names):
            o = net.bus_out_index(b)
            v = y[o : o + 2]
            if math.hypot(*v) > 1e-6 * net.v_rated:
                self._pll_phi[i] = math.atan2(v[1], v[0])
        self._update_references(initial=True)

    # ---- construction hooks -------------------------------------------------------------
    def _build_network(self) -> None:
        sc = self.scenario
        first: DGParameters = next(iter(self.nominal_params.values()))
        self.loads = [make_load(ld, first.v_peak, first.omega_0) for ld in sc.loads]
        self._load_by_name = {ld.name: ld for ld in self.loads}
        self.network = GridNetwork(self.true_params, self.loads, sc.network)
        N = len(self.dg_names)
        self._delta = np.zeros(N)
        self._dw = np.zeros(N)
        self._freq = np.full(N, self.f_0)
        self._harm = []
        for ld in self.loads:
            if isinstance(ld, HarmonicLoad):
                if ld.bus in self.dg_names:
                    ref = ("dg", self.dg_names.index(ld.bus))
                else:
                    ref = ("bus", self.network.bus_names.index(ld.bus))
                self._harm.append((ld, ref, self.network.harmonic_components(ld)))
        self._harm_angle: dict[str, float] = {}
        self._cpl = []
        for ld in self.loads:
            if isinstance(ld, ConstantPowerLoad):
                if ld.bus in self.dg_names:
                    self._cpl.append((ld, "dg", self.dg_names.index(ld.bus)))
                else:
                    self._cpl.append((ld, "bus", self.network.bus_names.index(ld.bus)))

    def _initial_state(self):
        modes = {self.scenario.dgs[g].initial_state for g in self.dg_names}
        if len(modes) != 1:
            raise ValueError("all DGs of a network need the same initial_state")
        z, U, angles = self.network.initial_state(
            self._cfg, {g: complex(*self.reference[g]) for g in self.dg_names}, modes.pop()
        )
        self._harm_angle = dict(angles)
        return z, U

    def _input_width(self) -> int:
        """[R u_old, R u_new, dw J R u_old, dw J R u_new, -dw^2/2 R u_old, -dw^2/2 R u_new]."""
        return 6 * self.n_u

    def _sub_input_map(self, blk, sub) -> np.ndarray:
        a = sub.start_ps / _PS  # sub-step start relative to t_k
        S = self._sel_mats[sub.sel]
        G0, G1, G2 = blk.Gamma_U, blk.Gamma_U1, blk.Gamma_U2
        M1 = a * G0 + G1
        M2 = a * a * G0 + 2.0 * a * G1 + G2
        return np.hstack([G0 @ S, M1 @ S, M2 @ S])

    def _alloc(self, cap: int) -> None:
        old = self._cap
        super()._alloc(cap)
        N = len(self.dg_names)
        nb = len(self.network.bus_names)
        new = {
            "_yown_buf": np.zeros((cap, N_OUT_PER_DG * N)),
            "_delta_buf": np.zeros((cap, N)),
            "_dw_buf": np.zeros((cap, N)),
            "_freq_buf": np.zeros((cap, N)),
            "_pll_buf": np.zeros((cap, 2 * nb)),
            "_pll_angle_buf": np.zeros((cap, nb)),
        }
        for name, arr in new.items():
            if old:
                prev = getattr(self, name)
                arr[: prev.shape[0]] = prev
            setattr(self, name, arr)

    # ---- references: PLLs and harmonic-load angles ---------------------------------------
    def _update_references(self, initial: bool = False) -> None:
        """At t_k (after the step to t_k and its events): the PLLs see the bus voltages at
        t_k; each harmonic load's exosystem is rotated to its reference angle half a period
        ahead (delta or PLL angle + speed * T_s / 2)."""
        net = self.network
        T = self.T_s
        if len(self.bus_names):
            y = self._C_out @ self._z
            for i, b in enumerate(self.bus_names):
                o = net.bus_out_index(b)
                vd, vq = y[o], y[o + 1]
                if math.hypot(vd, vq) > 1e-6 * net.v_rated:
                    e = math.atan2(vq, vd) - self._pll_phi[i]
                    e = (e + math.pi) % TWO_PI - math.pi
                else:
                    e = 0.0
                if initial:
                    e = 0.0
                self._pll_int[i] += e * T
                self._pll_dw[i] = self._pll_kp * e + self._pll_ki * self._pll_int[i]
        for ld, (kind, idx), comps in self._harm:
            if kind == "dg":
                target = self._delta[idx] + 0.5 * self._dw[idx] * T
            else:
                target = self._pll_phi[idx] + 0.5 * self._pll_dw[idx] * T
            kick = target - self._harm_angle.get(ld.name, 0.0)
            if kick != 0.0:
                for sl, mult in comps:
                    self._z[sl] = rot(mult * kick) @ self._z[sl]
            self._harm_angle[ld.name] = target

    # ---- API ----------------------------------------------------------------------------
    @property
    def frequencies(self) -> dict[str, float]:
        """Frequency [Hz] of each DG's frame (the last one set; f_0 initially)."""
        return {g: float(self._freq[j]) for j, g in enumerate(self.dg_names)}

    @property
    def delta(self) -> dict[str, float]:
        """Angle [rad] of each DG's frame against omega_0 t at t_k."""
        return {g: float(self._delta[j]) for j, g in enumerate(self.dg_names)}

    def _own(self, y: np.ndarray) -> np.ndarray:
        """DG part of an output vector rotated into the DGs' own frames."""
        N = len(self.dg_names)
        d = y[: N_OUT_PER_DG * N].reshape(N, 3, 2)
        return _rotate_pairs(d, -self._delta[:, None]).reshape(-1)

    def outputs(self) -> np.ndarray:
        """True outputs now: per DG [v_d, v_q, i_fd, i_fq, i_od, i_oq] in its own frame,
        then per network bus [v_d, v_q] in the common frame (copy)."""
        y = self._C_out @ self._z
        y[: self.network.n_out_dg] = self._own(y)
        return y

    def state(self, dg: str) -> np.ndarray:
        j = self.dg_names.index(dg)
        return self.outputs()[N_OUT_PER_DG * j : N_OUT_PER_DG * j + 4]

    def bus_voltage(self, bus: str) -> np.ndarray:
        """True dq voltage of a network bus at t_k (common frame)."""
        o = self.network.bus_out_index(bus)
        return (self._C_out @ self._z)[o : o + 2]

    def measure(self) -> dict[str, Measurement]:
        c = self._meas_cache
        if c is not None and c[0] == self.k:
            return c[1]
        y = self._own(self._C_out @ self._z) + self._noise_row(self.k)
        t = self.t
        out = {}
        for j, g in enumerate(self.dg_names):
            o = N_OUT_PER_DG * j
            parts = [y[o : o + 2].copy(), y[o + 2 : o + 4].copy(), y[o + 4 : o + 6].copy()]
            for p in parts:
                p.flags.writeable = False
            theta = (self.network.omega * t + self._delta[j]) % TWO_PI
            out[g] = Measurement(self.k, t, parts[0], parts[1], parts[2], theta)
        self._meas_cache = (self.k, out)
        return out

    def _set_frequencies(self, frequencies) -> None:
        if not frequencies:
            return
        for g, f in frequencies.items():
            if g not in self.dg_names:
                raise ValueError(
                    f"step(): frequencies: unknown DG {g!r}; DGs are {list(self.dg_names)}"
                )
            try:
                fv = float(f)
            except (TypeError, ValueError):
                raise ValueError(
                    f"step(): frequency for {g!r} must be a number, got {f!r}"
                ) from None
            if not (math.isfinite(fv) and 0.5 * self.f_0 < fv < 1.5 * self.f_0):
                raise ValueError(
                    f"step(): frequency for {g!r} must be finite and within 0.5..1.5 f_0, got {f!r}"
                )
            self._freq[self.dg_names.index(g)] = fv

    def step(self, u: dict, frequencies: dict | None = None) -> None:
        """Apply the commands u[dg] (own-frame dq inverter voltage, V) computed at k, with
        each DG's frame at ``frequencies[dg]`` Hz over [t_k, t_k+1) (missing DGs keep their
        last frequency); advance to k+1."""
        k = self.k
        if k >= self._cap:
            self._alloc(2 * self._cap)
        N = len(self.dg_names)
        U_new = self._take_commands(u, k)
        self._set_frequencies(frequencies)
        dw = TWO_PI * (self._freq - self.f_0)
        self._dw = dw
        self._uapp_buf[k] = U_new

        # record the sample at t_k (true, own frames; as measured)
        y = self._C_out @ self._z
        own = self._own(y)
        self._t_buf[k] = k * self.T_s
        self._y_buf[k] = y
        self._yown_buf[k] = own
        self._m_buf[k, : own.size] = own + self._noise_row(k)
        self._delta_buf[k] = self._delta
        self._dw_buf[k] = dw
        self._freq_buf[k] = self._freq
        nb = len(self.bus_names)
        if nb:
            self._pll_buf[k, 0::2] = self.f_0 + self._pll_dw / TWO_PI
            self._pll_buf[k, 1::2] = self._pll_dw
            self._pll_angle_buf[k] = self._pll_phi

        for ld, kind, idx in self._cpl:
            ld.set_frame_speed(dw[idx] if kind == "dg" else self._pll_dw[idx])

        # period input vector: [R u_old, R u_new, dw J R u_old, ..., -dw^2/2 R u_old, ...]
        a_old = _rotate_pairs(self._U_prev.reshape(N, 2), self._delta)
        a_new = _rotate_pairs(U_new.reshape(N, 2), self._delta)
        a2 = np.concatenate([a_old, a_new])  # (2N, 2): rows old then new
        dw2 = np.concatenate([dw, dw])[:, None]
        ja = a2[:, ::-1] * _JSIGN  # J a = [-a_q, a_d]
        W = np.concatenate([a2.ravel(), (dw2 * ja).ravel(), (-0.5 * dw2 * dw2 * a2).ravel()])
        ns = self.substeps
        row = k * ns
        fast_ok = k not in self._inner_event_steps and not self._force_loop
        if fast_ok and self._fast is not None:
            out = self._fast @ np.concatenate([self._z, W])
            n = self.network.n
            self._z = out[:n]
            self._fine_buf[row : row + ns] = out[n:].reshape(ns, -1)
        elif fast_ok:
            self._step_cpl(W, row)
        else:
            self._step_loop(k, W, row)
        self._U_prev = U_new
        self._delta = (self._delta + dw * self.T_s + math.pi) % TWO_PI - math.pi
        # PLL angles advance with their speed over the period
        if nb:
            self._pll_phi = (self._pll_phi + self._pll_dw * self.T_s + math.pi) % TWO_PI - math.pi
        self.k = k + 1
        self._apply_events((k + 1) * ns)
        self._update_references()
