"""Load models in the dq frame of their bus (amplitude-invariant Park, frame angle omega_0 t).

Every load is a set of 2-vector states (dq pairs) with linear dynamics driven by the bus
voltage, plus, for the constant-power load, a nonlinear current reference held over each
fine sub-step. Each model *stamps* its contribution into the network's continuous-time
matrices (see network.py):

* its own state rows of A (and of G, the matrix of the nonlinear inputs),
* its current drawn from the bus as a row block of the output map C_io (i_o = C_io z).

Ratings are at the bus' rated voltage: V_LL = V_base (line-to-line rms), so a dq voltage of
magnitude v_peak = V_base sqrt(2/3); three-phase power P + jQ = 1.5 v conj(i).

Complex numbers below stand for dq pairs: x = x_d + j x_q; multiplying by j is the matrix
J = [[0, -1], [1, 0]].
"""

from __future__ import annotations

import math

import numpy as np

from plant_sim_node.scenario import (
    ConstantImpedanceSpec,
    ConstantPowerSpec,
    HarmonicSpec,
    LoadSpec,
)

J2 = np.array([[0.0, -1.0], [1.0, 0.0]])
I2 = np.eye(2)


def _c2v(z: complex) -> np.ndarray:
    return np.array([z.real, z.imag])


def dq_rotation_speed(h: int) -> int:
    """Multiple of omega_0 at which harmonic h rotates in the dq frame.

    Orders h = 6n+1 (7, 13, ...) form positive-sequence sets and appear at +(h-1) omega_0;
    h = 6n-1 (5, 11, ...) are negative sequence and appear at -(h+1) omega_0.
    """
    if h % 6 == 1:
        return h - 1
    if h % 6 == 5:
        return -(h + 1)
    raise ValueError(f"harmonic order {h} is not of the form 6n +- 1")


class LoadModel:
    """Common interface. Subclasses define states, stamp() and the steady-state current."""

    kind = "load"

    def __init__(self, spec: LoadSpec, v_rated: float, omega: float):
        self.spec = spec
        self.name = spec.name
        self.bus = spec.bus
        self.t_on = spec.t_on
        self.t_off = spec.t_off
        self.v_rated = float(v_rated)  # rated peak phase voltage = dq magnitude [V]
        self.omega = float(omega)

    # --- structure --------------------------------------------------------------------
    state_names: tuple[str, ...] = ()
    n_inputs = 0  # size of the nonlinear input r (0 or 2)

    def stamp(self, A, G, C_io, own: dict[str, slice], v_sl: slice, r_sl: slice | None, connected):
        raise NotImplementedError

    def reset_on_disconnect(self) -> tuple[str, ...]:
        """States set to zero when the load is switched off (ideal interruption)."""
        return self.state_names

    # --- steady state at the fundamental ------------------------------------------------
    def steady_current(self, v: complex) -> complex:
        """Fundamental current drawn at a constant dq bus voltage v (steady state)."""
        raise NotImplementedError

    def steady_states(self, v: complex) -> dict[str, complex]:
        """Values of the load's states in steady state at bus voltage v (at t = 0)."""
        raise NotImplementedError

    def nonlinear_ref(self, v_d: float, v_q: float):  # pragma: no cover - CPL only
        raise NotImplementedError

    def describe(self) -> str:
        return self.kind


# --------------------------------------------------------------------------------------
class ConstantImpedanceLoad(LoadModel):
    """Constant impedance sized by S and lagging PF at rated voltage.

    series:   Z = V_LL^2 / S, R = Z pf, X = Z sqrt(1 - pf^2), L = X / omega_0; one current
              state: L di/dt = v - R i - j omega L i. At pf = 1 the load is a pure conductance
              (no state).
    parallel: R_p = V_LL^2 / P, L_p = V_LL^2 / (omega_0 Q); the conductance is algebraic
              (i = v / R_p), the inductor current a state: L_p di/dt = v - j omega L_p i.
    """

    kind = "constant_impedance"

    def __init__(self, spec: ConstantImpedanceSpec, v_rated: float, omega: float):
        super().__init__(spec, v_rated, omega)
        v_ll2 = 1.5 * self.v_rated**2  # V_LL^2
        S, pf = spec.S, spec.pf
        sin_phi = math.sqrt(max(0.0, 1.0 - pf * pf))
        self.topology = spec.topology
        if spec.topology == "series":
            Z = v_ll2 / S
            self.R = Z * pf
            self.L = Z * sin_phi / omega
            self.G = 1.0 / self.R if self.L == 0.0 else 0.0
        else:
            P, Q = S * pf, S * sin_phi
            self.R = v_ll2 / P
            self.G = 1.0 / self.R
            self.L = v_ll2 / (omega * Q) if Q > 0 else 0.0
        self.state_names = ("i",) if self.L > 0 else ()

    def stamp(self, A, G, C_io, own, v_sl, r_sl, connected):
        if not connected:
            return
        w = self.omega
        if self.G:
            C_io[:, v_sl] += self.G * I2
        if self.L > 0:
            s = own["i"]
            A[s, v_sl] += I2 / self.L
            A[s, s] += -w * J2 - (self.R / self.L if self.topology == "series" else 0.0) * I2
            C_io[:, s] += I2

    def steady_current(self, v: complex) -> complex:
        if self.topology == "series":
            return v / complex(self.R, self.omega * self.L)
        i = v * self.G
        if self.L > 0:
            i += v / complex(0.0, self.omega * self.L)
        return i

    def steady_states(self, v: complex) -> dict[str, complex]:
        if self.L == 0:
            return {}
        if self.topology == "series":
            return {"i": self.steady_current(v)}
        return {"i": v / complex(0.0, self.omega * self.L)}

    def describe(self) -> str:
        s = self.spec
        return f"constant_impedance {s.S / 1e3:g} kVA pf {s.pf:g} {s.topology}"


# --------------------------------------------------------------------------------------
class HarmonicLoad(LoadModel):
    """Nonlinear load: a fundamental plus harmonic current sources, exact in time.

    Phase a current (theta = omega_0 t, the bus frame angle, i.e. the regulated terminal
    voltage angle; alpha = acos(pf), lagging):

        i_a = I_1 cos(theta - alpha) + sum_h I_h cos(h (theta - alpha) + psi_h)

    with I_1 = S1 / (1.5 v_rated) and I_h = I_1 (THD/100) w_h / sqrt(sum w^2), w_h = 1/h
    ('inverse', the ideal six-pulse rectifier's spectrum) or 1 ('equal') or given weights.
    psi_h = pi for h = 6n-1 and 0 for h = 6n+1 ('rectifier': the Fourier series of the
    six-pulse bridge current, cos t - cos 5t/5 + cos 7t/7 - cos 11t/11 + ...), 0 ('zero')
    or given angles. Phases b, c are the same with theta -> theta -+ 2pi/3, so 5th/11th are
    negative and 7th/13th positive sequence. In dq each component is a rotating 2-vector
    w_h(t) = exp(n_h omega_0 J t) w_h(0) (n_h = h-1 or -(h+1)); these exosystem states make
    the injection exact under the matrix-exponential integration.

    fundamental 'current': the fundamental is the current source above (a known sinusoid,
    in phase with the frame for pf = 1). 'impedance': the fundamental is a series R-L sized
    by S1 and pf (so it follows the voltage); the harmonic magnitudes are set from the rated
    I_1, the current THD equals the target at rated voltage.
    """

    kind = "harmonic"

    def __init__(self, spec: HarmonicSpec, v_rated: float, omega: float):
        super().__init__(spec, v_rated, omega)
        self.I1 = spec.S1 / (1.5 * self.v_rated)
        self.alpha = math.acos(spec.pf)
        orders = list(spec.orders)
        if spec.distribution == "inverse":
            w = np.array([1.0 / h for h in orders])
        elif spec.distribution == "equal":
            w = np.ones(len(orders))
        else:
            w = np.asarray(spec.distribution, dtype=float)
        self.I_h = self.I1 * (spec.thd / 100.0) * w / np.sqrt(np.sum(w**2))
        if spec.phases == "rectifier":
            psi = [math.pi if h % 6 == 5 else 0.0 for h in orders]
        elif spec.phases == "zero":
            psi = [0.0] * len(orders)
        else:
            psi = [math.radians(p) for p in spec.phases]
        self.psi = np.array(psi)
        self.orders = tuple(orders)
        # exosystem components: (state suffix, speed multiple n, initial dq phasor)
        comps = []
        if spec.fundamental == "current":
            comps.append(("w1", 0, self.I1 * complex(math.cos(-self.alpha), math.sin(-self.alpha))))
        for h, Ih, ps in zip(orders, self.I_h, self.psi, strict=True):
            phi = ps - h * self.alpha  # i_a,h = I_h cos(h theta + phi)
            n = dq_rotation_speed(h)
            ph = phi if n >= 0 else -phi
            comps.append((f"w{h}", n, Ih * complex(math.cos(ph), math.sin(ph))))
        self.components = tuple(comps)
        names = [c[0] for c in comps]
        self.impedance = None
        if spec.fundamental == "impedance":
            self.impedance = ConstantImpedanceLoad(
                ConstantImpedanceSpec(
                    name=spec.name,
                    bus=spec.bus,
                    t_on=spec.t_on,
                    t_off=spec.t_off,
                    S=spec.S1,
                    pf=spec.pf,
                    topology="series",
                ),
                v_rated,
                omega,
            )
            if self.impedance.state_names:
                names.append("i1")
        self.state_names = tuple(names)

    @property
    def current_thd(self) -> float:
        """Designed current THD [%] (at rated voltage for fundamental='impedance')."""
        return 100.0 * float(np.sqrt(np.sum(self.I_h**2))) / self.I1

    def stamp(self, A, G, C_io, own, v_sl, r_sl, connected):
        w = self.omega
        for suffix, n, _ in self.components:
            s = own[suffix]
            A[s, s] += n * w * J2  # runs whether connected or not: phase is always exact
            if connected:
                C_io[:, s] += I2
        if connected and self.impedance is not None:
            imp = self.impedance
            if imp.G:
                C_io[:, v_sl] += imp.G * I2
            if "i1" in own:
                s = own["i1"]
                A[s, v_sl] += I2 / imp.L
                A[s, s] += -w * J2 - (imp.R / imp.L) * I2
                C_io[:, s] += I2

    def reset_on_disconnect(self) -> tuple[str, ...]:
        return ("i1",) if "i1" in self.state_names else ()

    def initial_exo(self) -> dict[str, complex]:
        return {suffix: ph for suffix, _, ph in self.components}

    def steady_current(self, v: complex) -> complex:
        i = 0j
        if self.spec.fundamental == "current":
            i += self.components[0][2]
        else:
            i += self.impedance.steady_current(v)
        return i

    def steady_states(self, v: complex) -> dict[str, complex]:
        st = self.initial_exo()
        if "i1" in self.state_names:
            st["i1"] = self.impedance.steady_current(v)
        return st

    def abc_current(self, t, theta=None):
        """Phase currents (3, n) of the load by its defining formula (for checks)."""
        t = np.asarray(t, dtype=float)
        th = self.omega * t if theta is None else theta
        out = np.zeros((3,) + t.shape)
        for p in range(3):
            thp = th - 2.0 * math.pi * p / 3.0
            if self.spec.fundamental == "current":
                out[p] += self.I1 * np.cos(thp - self.alpha)
            for h, Ih, ps in zip(self.orders, self.I_h, self.psi, strict=True):
                out[p] += Ih * np.cos(h * (thp - self.alpha) + ps)
        return out

    def describe(self) -> str:
        s = self.spec
        return (
            f"harmonic S1 {s.S1 / 1e3:g} kVA pf {s.pf:g} orders {list(s.orders)} "
            f"THD {s.thd:g} % ({s.fundamental} fundamental)"
        )


# --------------------------------------------------------------------------------------
class ConstantPowerLoad(LoadModel):
    """Regulated converter drawing constant P, Q; first-order lag on the drawn current.

        tau di/dt = r(v) - i,   r(v) = (P - jQ) v / (1.5 |v|^2)     (dq, bus frame)

    so that in steady state 1.5 v conj(i) = P + jQ. Below |v| < v_min_pu v_rated the reference
    is held at the magnitude it has at v_min (constant current along v): no singularity at
    v = 0. r is evaluated from the bus voltage at the start of each fine sub-step and held over
    it. Its incremental resistance is negative (-1.5 |v|^2 / P at pf 1) within the lag's bandwidth.
    """

    kind = "constant_power"
    n_inputs = 2

    def __init__(self, spec: ConstantPowerSpec, v_rated: float, omega: float):
        super().__init__(spec, v_rated, omega)
        self.P = spec.P
        self.Q = spec.Q
        self.tau = spec.tau
        self.v_min = spec.v_min_pu * self.v_rated
        self.state_names = ("i",)
        self._k = 2.0 / 3.0
        self._vmin2 = self.v_min**2
        self._comp = 0.0  # dw tau of the frame correction (multi-DG networks), see below

    def set_frame_speed(self, dw: float) -> None:
        """Multi-DG networks: the lag is integrated in the common omega_0 frame while the
        bus voltage rotates at omega_0 + dw. The reference is then scaled by (1 + j dw tau),
        so that the steady-state current is exactly r(v) (P, Q drawn exactly); dw = 0 (the
        single-DG case) leaves it untouched."""
        self._comp = float(dw) * self.tau

    def stamp(self, A, G, C_io, own, v_sl, r_sl, connected):
        if not connected:
            return
        s = own["i"]
        A[s, s] += -I2 / self.tau
        G[s, r_sl] += I2 / self.tau
        C_io[:, s] += I2

    def nonlinear_ref(self, v_d: float, v_q: float):
        v2 = v_d * v_d + v_q * v_q
        if v2 >= self._vmin2:
            k = self._k / v2
        elif v2 > 0.0:
            k = self._k / (self.v_min * math.sqrt(v2))
        else:
            rd, rq = self._k * self.P / self.v_min, -self._k * self.Q / self.v_min
            if self._comp:
                return rd - self._comp * rq, rq + self._comp * rd
            return rd, rq
        rd, rq = k * (self.P * v_d + self.Q * v_q), k * (self.P * v_q - self.Q * v_d)
        if self._comp:
            return rd - self._comp * rq, rq + self._comp * rd
        return rd, rq

    def steady_current(self, v: complex) -> complex:
        r = self.nonlinear_ref(v.real, v.imag)
        return complex(r[0], r[1])

    def steady_states(self, v: complex) -> dict[str, complex]:
        return {"i": self.steady_current(v)}

    def describe(self) -> str:
        return (
            f"constant_power P {self.P / 1e3:g} kW Q {self.Q / 1e3:g} kvar "
            f"tau {self.tau * 1e3:g} ms"
        )


def make_load(spec: LoadSpec, v_rated: float, omega: float) -> LoadModel:
    if isinstance(spec, ConstantImpedanceSpec):
        return ConstantImpedanceLoad(spec, v_rated, omega)
    if isinstance(spec, HarmonicSpec):
        return HarmonicLoad(spec, v_rated, omega)
    if isinstance(spec, ConstantPowerSpec):
        return ConstantPowerLoad(spec, v_rated, omega)
    raise TypeError(f"unknown load spec {type(spec).__name__}")


def power(v: complex, i: complex) -> tuple[float, float]:
    """Three-phase (P, Q) of dq voltage v and current i: P + jQ = 1.5 v conj(i)."""
    s = 1.5 * v * i.conjugate()
    return s.real, s.imag
