"""The frames that turn against the common frame: each DG's own (droop) dq frame and the
SRF-PLL of each network bus, with the reference angles of the loads that follow them.

The network (network.py) is LTI in a common frame rotating at omega_0. What is time varying
is only the rotation between each DG's own frame and the common one,
delta_i(t) = theta_i - omega_0 t (docs/multi_dg.md):

* the frequency f_i given to make_step() at k acts over [t_k, t_k+1) (held; delta_i is integrated
  exactly: delta_{k+1} = delta_k + 2 pi (f_i - f_0) T_s). It acts from t_k, the voltage
  command from t_k + delay; the droop changes f by ~1e-4 Hz per step, so the 202 us of
  difference is ~1e-7 rad.
* over the period the held dq command u_i appears in the common frame as
  U^c(t) = R(delta_k) R(dw tau) u_i, with R(dw tau) = I + dw tau J - (dw tau)^2/2 I
  + O((dw tau)^3); the polynomial inputs are integrated exactly (the input moments of
  Network.discrete), so the one-period map stays a fixed matrix times
  [z; R u; dw J R u; -dw^2/2 R u] (old and new command). The truncation error is
  (dw T_s)^3/6: 8e-11 at 0.5 Hz.
* measurements (and the log's x, i_o, dq fine-grid data) are rotated into each DG's frame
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

Without a ``network`` section (``rotating`` False) every DG's frame is the common frame:
frequencies other than f_0 are refused, the command is held constant in dq over each
sub-step and nothing is rotated (the plant of docs/plant.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from plant_sim_node.loads import ConstantPowerLoad, HarmonicLoad
from plant_sim_node.network import DiscreteBlock, Network, rot
from plant_sim_node.scenario import PLLSpec

TWO_PI = 2.0 * math.pi
_JSIGN = np.array([-1.0, 1.0])


def rotate_pairs(data: np.ndarray, angle) -> np.ndarray:
    """Rotate dq pairs (..., 2) by angle (...) [rad] (positive: own -> common)."""
    c, s = np.cos(angle), np.sin(angle)
    d, q = data[..., 0], data[..., 1]
    out = np.empty(np.broadcast_shapes(data.shape, np.shape(angle) + (2,)))
    out[..., 0] = c * d - s * q
    out[..., 1] = s * d + c * q
    return out


class DGFrames:
    """Angles and speeds of the DG frames (delta, dw, freq: one entry per DG) and of the bus
    PLLs (pll_phi, pll_dw: one per network bus), advanced one sampling period at a time."""

    def __init__(
        self,
        network: Network,
        f_0: float,
        T_s: float,
        pll: PLLSpec | None = None,
        *,
        rotating: bool,
    ):
        if not (math.isfinite(f_0) and f_0 > 0):
            raise ValueError(f"f_0 must be finite and > 0, got {f_0!r}")
        if not (math.isfinite(T_s) and T_s > 0):
            raise ValueError(f"T_s must be finite and > 0, got {T_s!r}")
        self.network = network
        self.rotating = bool(rotating)
        self.f_0 = f_0
        self.T_s = T_s
        N, nb = len(network.dg_names), len(network.bus_names)
        self.delta = np.zeros(N)
        self.dw = np.zeros(N)
        self.freq = np.full(N, f_0)
        pll = pll if pll is not None else PLLSpec()
        wn = TWO_PI * pll.bandwidth_hz
        self._pll_kp = 2.0 * pll.zeta * wn
        self._pll_ki = wn * wn
        self.pll_phi = np.zeros(nb)
        self.pll_dw = np.zeros(nb)
        self._pll_int = np.zeros(nb)
        # the loads whose reference follows a frame: (load, (kind, index)) with kind "dg"/"bus"
        self._harm, self._cpl = [], []
        for ld in network.loads if self.rotating else ():
            ref = self._frame_of(ld.bus)
            if isinstance(ld, HarmonicLoad):
                self._harm.append((ld, ref, network.harmonic_components(ld)))
            elif isinstance(ld, ConstantPowerLoad):
                self._cpl.append((ld, ref))
        self._harm_angle: dict[str, float] = {}

    def _frame_of(self, bus: str) -> tuple[str, int]:
        net = self.network
        if bus in net.dg_names:
            return ("dg", net.dg_names.index(bus))
        return ("bus", net.bus_names.index(bus))

    # ---- the sub-step maps ------------------------------------------------------------
    def input_width(self) -> int:
        """Size of the per-period input vector: [u_{k-1}; u_k] (2 n_u), rotating:
        [R u_old, R u_new, dw J R u_old, dw J R u_new, -dw^2/2 R u_old, -dw^2/2 R u_new]."""
        return (6 if self.rotating else 2) * self.network.n_u

    def sub_input_map(self, blk: DiscreteBlock, start: float, S: np.ndarray) -> np.ndarray:
        """Map of the period's input vector onto one sub-step's state increment; ``start``
        [s] is the sub-step's start after t_k, S selects old or new command per DG."""
        if not self.rotating:
            return blk.Gamma_U @ S
        G0, G1, G2 = blk.Gamma_U, blk.Gamma_U1, blk.Gamma_U2
        M1 = start * G0 + G1
        M2 = start * start * G0 + 2.0 * start * G1 + G2
        return np.hstack([G0 @ S, M1 @ S, M2 @ S])

    # ---- one period -------------------------------------------------------------------
    def start(self, z: np.ndarray, C_out: np.ndarray, harmonic_angles: Mapping[str, float]):
        """At t = 0: the PLLs lock onto the initial bus voltages, the harmonic loads'
        reference angles are those of the initial state (Network.initial_state)."""
        self._harm_angle = dict(harmonic_angles)
        if len(self.pll_phi):
            y = C_out @ z
            for i, b in enumerate(self.network.bus_names):
                o = self.network.bus_out_index(b)
                v = y[o : o + 2]
                if math.hypot(*v) > 1e-6 * self.network.v_rated:
                    self.pll_phi[i] = math.atan2(v[1], v[0])
        self.update_references(z, C_out, initial=True)

    def begin_period(self, frequencies: Mapping[str, float] | None) -> None:
        """Frequencies [Hz] of the DG frames over [t_k, t_k+1) (missing DGs keep theirs);
        all are checked before any is set."""
        names = self.network.dg_names
        new = {}
        for g, f in (frequencies or {}).items():
            if g not in names:
                raise ValueError(
                    f"make_step(): frequencies: unknown DG {g!r}; DGs are {list(names)}"
                )
            try:
                fv = float(f)
            except (TypeError, ValueError):
                raise ValueError(
                    f"make_step(): frequency for {g!r} must be a number, got {f!r}"
                ) from None
            if not (math.isfinite(fv) and 0.5 * self.f_0 < fv < 1.5 * self.f_0):
                raise ValueError(
                    f"make_step(): frequency for {g!r} must be finite and within "
                    f"0.5..1.5 f_0, got {f!r}"
                )
            if not self.rotating and fv != self.f_0:
                raise ValueError(
                    f"make_step(): frequency {f!r} for {g!r}: DG frequencies other than f_0 "
                    "need a scenario with a 'network' section"
                )
            new[names.index(g)] = fv
        if not self.rotating:
            return
        for j, fv in new.items():
            self.freq[j] = fv
        self.dw = TWO_PI * (self.freq - self.f_0)
        for ld, (kind, idx) in self._cpl:
            ld.set_frame_speed(self.dw[idx] if kind == "dg" else self.pll_dw[idx])

    def period_inputs(self, U_prev: np.ndarray, U_new: np.ndarray) -> np.ndarray:
        """The period's input vector (see input_width) from the own-frame commands acting
        before and after the delay instant."""
        if not self.rotating:
            return np.concatenate([U_prev, U_new])
        N = len(self.delta)
        a_old = rotate_pairs(U_prev.reshape(N, 2), self.delta)
        a_new = rotate_pairs(U_new.reshape(N, 2), self.delta)
        a2 = np.concatenate([a_old, a_new])  # (2N, 2): rows old then new
        dw2 = np.concatenate([self.dw, self.dw])[:, None]
        ja = a2[:, ::-1] * _JSIGN  # J a = [-a_q, a_d]
        return np.concatenate([a2.ravel(), (dw2 * ja).ravel(), (-0.5 * dw2 * dw2 * a2).ravel()])

    def end_period(self) -> None:
        """Advance the frame angles over T_s with the speeds of the period."""
        if not self.rotating:
            return
        T = self.T_s
        self.delta = (self.delta + self.dw * T + math.pi) % TWO_PI - math.pi
        if len(self.pll_phi):
            self.pll_phi = (self.pll_phi + self.pll_dw * T + math.pi) % TWO_PI - math.pi

    def update_references(self, z: np.ndarray, C_out: np.ndarray, initial: bool = False):
        """At t_k (after the step to t_k and its events): the PLLs see the bus voltages at
        t_k; each harmonic load's exosystem (in z, rotated in place) is turned to its
        reference angle half a period ahead (delta or PLL angle + speed * T_s / 2)."""
        T = self.T_s
        net = self.network
        if len(self.pll_phi):
            y = C_out @ z
            for i, b in enumerate(net.bus_names):
                o = net.bus_out_index(b)
                vd, vq = y[o], y[o + 1]
                e = 0.0
                if not initial and math.hypot(vd, vq) > 1e-6 * net.v_rated:
                    e = math.atan2(vq, vd) - self.pll_phi[i]
                    e = (e + math.pi) % TWO_PI - math.pi
                self._pll_int[i] += e * T
                self.pll_dw[i] = self._pll_kp * e + self._pll_ki * self._pll_int[i]
        for ld, (kind, idx), comps in self._harm:
            if kind == "dg":
                target = self.delta[idx] + 0.5 * self.dw[idx] * T
            else:
                target = self.pll_phi[idx] + 0.5 * self.pll_dw[idx] * T
            kick = target - self._harm_angle.get(ld.name, 0.0)
            if kick != 0.0:
                for sl, mult in comps:
                    z[sl] = rot(mult * kick) @ z[sl]
            self._harm_angle[ld.name] = target

    # ---- frame changes ----------------------------------------------------------------
    def to_own(self, y: np.ndarray) -> np.ndarray:
        """DG part of an output vector in the DGs' own frames."""
        n = self.network.n_out_dg
        if not self.rotating:
            return y[:n]
        d = y[:n].reshape(-1, 3, 2)
        return rotate_pairs(d, -self.delta[:, None]).reshape(-1)

    def park_angle(self, j: int, t: float) -> float:
        """Park angle of DG j's own frame at t: omega_0 t + delta_j (mod 2 pi)."""
        return (self.network.omega * t + self.delta[j]) % TWO_PI

    @property
    def bus_frequencies(self) -> np.ndarray:
        """Frequency [Hz] of each bus PLL."""
        return self.f_0 + self.pll_dw / TWO_PI
