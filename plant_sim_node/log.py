"""The record of a plant run: per-step samples and the fine grid, written by the simulator.

Arrays are views trimmed to the steps done (copy before modifying); per-DG and per-bus values
are dicts. Per step k (length K): ``t``, ``x[dg]`` (K, 4) true state at t_k, ``i_o[dg]``
(K, 2) true output current, ``measured[dg]`` (K, 6) noisy [v_d, v_q, i_fd, i_fq, i_od, i_oq]
(all in the DG's own frame), ``u_cmd[dg]`` / ``u_applied[dg]`` (K, 2) commanded and (after
saturation) applied command, ``saturated[dg]`` (K,) bool, ``p[dg]``, ``q[dg]`` true
instantaneous power, ``frequency[dg]`` (K,) [Hz] of the DG's frame over step k, ``delta[dg]``
(K,) its angle against omega_0 t at t_k (f_0 and 0 without a network section); per network
bus ``bus_v_dq[b]`` (K, 2) (common frame), ``bus_voltage[b]`` (K,) |v| [V, dq peak phase,
600 V side], ``bus_voltage_pu[b]``, ``bus_frequency[b]`` (K,) [Hz, PLL], ``bus_angle[b]``.
Fine grid (K * substeps samples, uniform at fs_fine): ``t_fine``, ``v_dq_fine[dg]``,
``i_f_dq_fine[dg]``, ``i_o_dq_fine[dg]`` (n, 2) in the DG's own frame, ``bus_v_dq_fine[b]``,
and abc waveforms ``v_abc[dg]``, ``i_f_abc[dg]``, ``i_o_abc[dg]``, ``bus_v_abc[b]`` (3, n)
(from the common-frame data with theta = omega_0 t). ``events``: [(t, description)],
``saturation_count[dg]``.
"""

from __future__ import annotations

import numpy as np

from plant_sim_node.frames import DGFrames, rotate_pairs
from plant_sim_node.network import N_OUT_PER_DG, Network
from plant_sim_node.transforms import inv_park


class SimulationLog:
    """Growable buffers of one run and their views (see the module docstring)."""

    def __init__(
        self,
        network: Network,
        frames: DGFrames,
        T_s: float,
        substeps: int,
        limits: dict[str, tuple[np.ndarray, np.ndarray]],
        capacity: int,
    ):
        self.events: list[tuple[float, str]] = []
        self.T_s = T_s
        self.h_fine = T_s / substeps
        self.fs_fine = 1.0 / self.h_fine
        self.f_0 = frames.f_0
        self.omega = network.omega
        self.dg_names = network.dg_names
        self.bus_names = network.bus_names
        self.saturation_count = dict.fromkeys(self.dg_names, 0)
        self.n = 0  # steps recorded
        self._substeps = substeps
        self._rotating = frames.rotating
        self._v_rated = network.v_rated
        self._n_out = network.n_out
        self._n_out_dg = network.n_out_dg
        self._limits = limits
        self._abc_cache: dict = {}
        self._own_cache: dict = {}
        self._cap = 0
        self._grow(max(capacity, 1))

    # ---- writing (the simulator) -----------------------------------------------------
    def _grow(self, cap: int) -> None:
        N, nb, ns = len(self.dg_names), len(self.bus_names), self._substeps
        new = {
            "_t": np.zeros(cap),
            "_y": np.zeros((cap, self._n_out)),
            "_measured": np.zeros((cap, self._n_out_dg)),
            "_u_cmd": np.zeros((cap, 2 * N)),
            "_u_applied": np.zeros((cap, 2 * N)),
            "_saturated": np.zeros((cap, N), dtype=bool),
            "_fine": np.zeros((cap * ns, self._n_out)),
            "_bus_frequency": np.zeros((cap, nb)),
            "_bus_angle": np.zeros((cap, nb)),
        }
        if self._rotating:
            new |= {
                "_y_own": np.zeros((cap, self._n_out_dg)),
                "_delta": np.zeros((cap, N)),
                "_dw": np.zeros((cap, N)),
                "_frequency": np.zeros((cap, N)),
            }
        for name, arr in new.items():
            if self._cap:
                old = getattr(self, name)
                arr[: old.shape[0]] = old
            setattr(self, name, arr)
        if not self._rotating:  # every DG frame is the common frame, at f_0, forever
            self._y_own = self._y[:, : self._n_out_dg]
            self._delta = np.zeros((cap, N))
            self._dw = np.zeros((cap, N))
            self._frequency = np.full((cap, N), self.f_0)
        self._cap = cap

    def record_sample(
        self,
        k: int,
        y: np.ndarray,
        y_own: np.ndarray,
        measured: np.ndarray,
        u_cmd,
        u_applied: np.ndarray,
        saturated: list[bool],
        frames: DGFrames,
    ) -> None:
        """Step k's sample at t_k (outputs in the common and the own frames, as measured),
        its commands and the frames acting over [t_k, t_k+1)."""
        if k >= self._cap:
            self._grow(2 * self._cap)
        self._t[k] = k * self.T_s
        self._y[k] = y
        self._measured[k] = measured
        self._u_cmd[k] = u_cmd
        self._u_applied[k] = u_applied
        self._saturated[k] = saturated
        if any(saturated):
            for g, s in zip(self.dg_names, saturated, strict=True):
                self.saturation_count[g] += s
        if not self._rotating:
            return
        self._y_own[k] = y_own
        self._delta[k] = frames.delta
        self._dw[k] = frames.dw
        self._frequency[k] = frames.freq
        if len(self.bus_names):
            self._bus_frequency[k] = frames.bus_frequencies
            self._bus_angle[k] = frames.pll_phi

    def fine_block(self, k: int) -> np.ndarray:
        """The (substeps, n_out) rows of step k on the fine grid (common frame), to fill."""
        ns = self._substeps
        return self._fine[k * ns : (k + 1) * ns]

    # ---- per step ---------------------------------------------------------------------
    @property
    def k(self) -> np.ndarray:
        return np.arange(self.n)

    @property
    def t(self) -> np.ndarray:
        return self._t[: self.n]

    def _per_dg(self, buf, lo, hi, width=N_OUT_PER_DG, rows: slice | None = None):
        rows = slice(0, self.n) if rows is None else rows
        return {g: buf[rows, width * j + lo : width * j + hi] for j, g in enumerate(self.dg_names)}

    def _per_dg_column(self, buf):
        K = self.n
        return {g: buf[:K, j] for j, g in enumerate(self.dg_names)}

    def _per_bus_column(self, buf):
        K = self.n
        return {b: buf[:K, i] for i, b in enumerate(self.bus_names)}

    @property
    def x(self):
        return self._per_dg(self._y_own, 0, 4)

    @property
    def i_o(self):
        return self._per_dg(self._y_own, 4, 6)

    @property
    def p(self):
        """True instantaneous active power [W] at t_k per DG: 1.5 (v_d i_od + v_q i_oq)."""
        return self._p(slice(0, self.n))

    def _p(self, rows: slice) -> dict:
        x, i_o = (
            self._per_dg(self._y_own, 0, 4, rows=rows),
            self._per_dg(self._y_own, 4, 6, rows=rows),
        )
        return {g: 1.5 * np.sum(x[g][:, :2] * i_o[g], axis=1) for g in x}

    @property
    def q(self):
        """True instantaneous reactive power [var] at t_k per DG: 1.5 (v_q i_od - v_d i_oq)."""
        return self._q(slice(0, self.n))

    def _q(self, rows: slice) -> dict:
        x, i_o = (
            self._per_dg(self._y_own, 0, 4, rows=rows),
            self._per_dg(self._y_own, 4, 6, rows=rows),
        )
        return {g: 1.5 * (x[g][:, 1] * i_o[g][:, 0] - x[g][:, 0] * i_o[g][:, 1]) for g in x}

    @property
    def violation(self):
        """Per step: the true state [v_d, v_q, i_fd, i_fq] is outside the DG's limits."""
        return self._violation(slice(0, self.n))

    def _violation(self, rows: slice) -> dict:
        out = {}
        for g, x in self._per_dg(self._y_own, 0, 4, rows=rows).items():
            lo, hi = self._limits[g]
            out[g] = np.any((x < lo) | (x > hi), axis=1)
        return out

    def steps(self, names, k0: int, k1: int) -> dict[str, dict]:
        """The per-step fields ``names`` (per DG) of steps k0..k1-1: as the properties of
        those names sliced to these rows, the derived ones (p, q, violation) computed on
        these rows only (not on the whole run at every call)."""
        derived = {"p": self._p, "q": self._q, "violation": self._violation}
        rows = slice(k0, min(k1, self.n))
        out = {}
        for name in names:
            if name in derived:
                out[name] = derived[name](rows)
            else:
                out[name] = {g: v[rows] for g, v in getattr(self, name).items()}
        return out

    @property
    def violation_count(self) -> dict[str, int]:
        return {g: int(np.sum(v)) for g, v in self.violation.items()}

    @property
    def measured(self):
        return self._per_dg(self._measured, 0, 6)

    @property
    def u_cmd(self):
        return self._per_dg(self._u_cmd, 0, 2, width=2)

    @property
    def u_applied(self):
        return self._per_dg(self._u_applied, 0, 2, width=2)

    @property
    def saturated(self):
        return self._per_dg_column(self._saturated)

    @property
    def frequency(self):
        return self._per_dg_column(self._frequency)

    @property
    def delta(self):
        return self._per_dg_column(self._delta)

    @property
    def bus_v_dq(self):
        K, o = self.n, self._n_out_dg
        return {b: self._y[:K, o + 2 * i : o + 2 * i + 2] for i, b in enumerate(self.bus_names)}

    @property
    def bus_voltage(self):
        return {b: np.hypot(v[:, 0], v[:, 1]) for b, v in self.bus_v_dq.items()}

    @property
    def bus_voltage_pu(self):
        return {b: v / self._v_rated for b, v in self.bus_voltage.items()}

    @property
    def bus_frequency(self):
        return self._per_bus_column(self._bus_frequency)

    @property
    def bus_angle(self):
        return self._per_bus_column(self._bus_angle)

    # ---- fine grid --------------------------------------------------------------------
    @property
    def n_fine(self) -> int:
        return self.n * self._substeps

    @property
    def t_fine(self) -> np.ndarray:
        return np.arange(self.n_fine) * self.h_fine

    def abc_source_fine(self, lo: int) -> dict:
        """The fine dq data (channels lo, lo+1: 0 = v, 2 = i_f, 4 = i_o) in the common frame,
        from which the abc waveforms are computed with theta = omega_0 t."""
        nf = self.n_fine
        return {
            g: self._fine[:nf, N_OUT_PER_DG * j + lo : N_OUT_PER_DG * j + lo + 2]
            for j, g in enumerate(self.dg_names)
        }

    def _fine_delta(self) -> np.ndarray:
        """delta of every DG on the fine grid (n_fine, N)."""
        K, ns = self.n, self._substeps
        tau = np.arange(ns) * self.h_fine
        d = self._delta[:K, None, :] + self._dw[:K, None, :] * tau[None, :, None]
        return d.reshape(K * ns, -1)

    def _fine_own(self, lo: int) -> dict:
        """Fine dq data of channels lo, lo+1 in each DG's own frame."""
        common = self.abc_source_fine(lo)
        if not self._rotating:
            return common
        key = (lo, self.n_fine)
        hit = self._own_cache.get(key)
        if hit is None:
            dl = self._fine_delta()
            hit = {g: rotate_pairs(d, -dl[:, j]) for j, (g, d) in enumerate(common.items())}
            self._own_cache = {k: v for k, v in self._own_cache.items() if k[1] == key[1]}
            self._own_cache[key] = hit
        return hit

    @property
    def v_dq_fine(self):
        return self._fine_own(0)

    @property
    def i_f_dq_fine(self):
        return self._fine_own(2)

    @property
    def i_o_dq_fine(self):
        return self._fine_own(4)

    def _abc(self, lo):
        nf = self.n_fine
        key = (lo, nf)
        hit = self._abc_cache.get(key)
        if hit is None:
            theta = self.omega * self.t_fine
            hit = {
                g: inv_park(d[:, 0], d[:, 1], theta) for g, d in self.abc_source_fine(lo).items()
            }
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

    @property
    def bus_v_dq_fine(self):
        nf, o = self.n_fine, self._n_out_dg
        return {b: self._fine[:nf, o + 2 * i : o + 2 * i + 2] for i, b in enumerate(self.bus_names)}

    @property
    def bus_v_abc(self):
        theta = self.omega * self.t_fine
        return {b: inv_park(d[:, 0], d[:, 1], theta) for b, d in self.bus_v_dq_fine.items()}

    def as_arrays(self) -> dict[str, np.ndarray]:
        """Flat dict of copies (e.g. for np.savez): keys like 'dg1/x', 'dg1/v_abc',
        'pcc/bus_voltage'."""
        out = {"t": self.t.copy(), "t_fine": self.t_fine}
        per_dg = (
            "x",
            "i_o",
            "measured",
            "u_cmd",
            "u_applied",
            "saturated",
            "frequency",
            "delta",
            "p",
            "q",
            "v_dq_fine",
            "i_f_dq_fine",
            "i_o_dq_fine",
            "v_abc",
            "i_o_abc",
        )
        per_bus = ("bus_v_dq", "bus_voltage", "bus_frequency", "bus_v_abc")
        for name in per_dg + per_bus:
            for g, arr in getattr(self, name).items():
                out[f"{g}/{name}"] = np.array(arr)
        out["events_t"] = np.array([e[0] for e in self.events])
        out["events"] = np.array([e[1] for e in self.events])
        return out
