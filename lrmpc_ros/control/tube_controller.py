"""The microgrid instance of the tube MPC: controllers ``mpc``, ``rmpc`` and ``lrmpc``.

One class, three kinds, all on the generic :class:`lrmpc_ros.tube.TubeMPC`:

* ``mpc``: nominal MPC, no tube (S = {0}, x~_0 = x_t); feed-forward of the measured load
  current held over the horizon.
* ``rmpc``: tube MPC with the worst-case disturbance set W = E W_1 (+) W_2 (eq. (W)):
  W_1 a fixed box of half-width ``rmpc_w1_halfwidth_a`` around the held measurement.
* ``lrmpc``: the paper's learning tube MPC (Algorithm 1, eq. (OptimFinal)): the GP
  estimate gives the feed-forward mu* over the horizon and the learned set W-hat(k)
  of eq. (distsethat), whose half-widths re-tighten the constraints every step
  (a mat-vec, eq. (constraints)).

Model. The delay-augmented discrete model z = [v_d, v_q, i_fd, i_fq, u_d(k-1), u_q(k-1)]
of :func:`lrmpc_ros.model.delay_augmented_model` (exact for the 202 us delay), on the
*nominal* filter; the true plant differs by dR, dL, dC.

Disturbance mean over the horizon. The ZOH model holds i_o over a period: for lrmpc the
feed-forward w_bar_j of interval j is the zero-order-hold equivalent of the predicted
load current over [k+j, k+j+1), and W-hat_1 is learned from the realised errors
(control/preview.py, docs/preview.md); for mpc and rmpc w_bar_j is the measured i_o(k).

Offset-free tracking. Penalising u~ - u_r (README item 2) removes the offset caused by
the load, not the one caused by the parametric error: with dL = 20 % the nominal
steady state misses by about 0.4 V on v_d and 1.6 V on v_q. A slow integrator on the
measured tracking error shifts the reference given to the QP,
r_eff(k) = r + g sum_j (r - v(j)), g = ``reference_integral_gain`` (0.03 per step:
a time constant of ~8 ms); it removes the offset (measured: below 0.01 V) and costs
about 0.1 percentage point of THD. (An equivalent-load-current disturbance observer
was tried first and destabilised the loop.)

W_2 (parametric error, ||w_2||_inf <= L_2). Over the whole state box the bound is
meaningless (about 5.7 kV on the voltage rows). It is therefore evaluated, exactly, over
the operating envelope: steady states (x_r, u_r) of every reference within
``w2_reference_band_pu`` and load current within ``w2_load_current_pu`` of the rating,
plus deviations of +-``w2_dv_pu`` (voltage), +-``w2_di_pu`` (current) and +-``w2_du_pu``
(input) around them, maximised over a grid of the parameter box
|dR/R| <= dR_rel, |dL/L| <= dL_rel, |dC/C| <= dC_rel (vertices, centre and mid-points:
the ZOH matrices are not affine in the parameters). See the README. K's search has its
own deviations (``ancillary_w2_*``, :func:`search_envelope_bound`, by default the same):
a wider tube envelope, e.g. config/lrmpc_ripple_envelope.yaml for the harmonic loads'
ripple, then leaves K and its harmonic rejection as they are (docs/robustness.md "The
envelope of W_2").
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from lrmpc_ros.common.dg import DGParameters
from lrmpc_ros.control.base import (
    ControllerInput,
    ControllerOutput,
    check_finite_vector,
)
from lrmpc_ros.control.harmonic_compensation import (
    HarmonicCompensator,
    compensated_orders,
    sequence_gain,
)
from lrmpc_ros.control.model_error import RealisedModelErrorBound
from lrmpc_ros.control.model_error_preview import PREVIEWED_ROWS, ModelErrorPreview
from lrmpc_ros.control.parameter_estimate import FilterParameterEstimator, filter_parameters
from lrmpc_ros.control.preview import CANDIDATES, PREVIEW_MEANS, W1_MODES, Preview
from lrmpc_ros.control.robust_design import (
    TUBE_ROOM_SHARE,
    robust_ancillary_gain,
    robust_design_key,
)
from lrmpc_ros.model.lc_filter import (
    continuous_matrices,
    delay_augmented_model,
    steady_state_operator,
)
from lrmpc_ros.tube import (
    Box,
    BoxDisturbance,
    Constraints,
    Polytope,
    TubeMPC,
    TubeMPCOptions,
)

KINDS = ("mpc", "rmpc", "lrmpc")
#: mpc.harmonic_compensation: the controllers that add the learned ripple input
HARMONIC_COMPENSATION = {"none": (), "lrmpc": ("lrmpc",), "tube": ("rmpc", "lrmpc")}
STATE_ROWS = ("v_d", "v_q", "i_fd", "i_fq")
#: TubeControllerConfig's model filter, (dR/R, dL/L, dC/C) relative to the DG's nominal
MODEL_FILTER_FIELDS = ("model_dR_rel", "model_dL_rel", "model_dC_rel")
#: mpc.lrmpc_w2: learned (control/model_error.py), periodic (and w_2 previewed in the
#: nominal model, control/model_error_preview.py), design (rmpc's parametric L2)
W2_MODES = ("learned", "periodic", "design")


@dataclass(frozen=True)
class TubeControllerConfig:
    """Settings of the mpc / rmpc / lrmpc controllers (ROS parameters ``mpc.*``).

    Weights act on the delay-augmented state [v (V), i_f (A), u_prev (V)] and input (V).
    """

    horizon: int = 5
    # stage weights, chosen over the box (docs/robustness.md): the implicit law of the
    # nominal plan stays Schur at every vertex, for mpc (P = DARE) and for the tube
    # controllers (P = Lyapunov of the robust K)
    q_v: float = 1.0  # weight on (v - v_r)^2 per V^2
    q_i: float = 0.1  # weight on (i_f - i_r)^2 per A^2: damps the LC resonance
    q_u_prev: float = 0.0
    r_u: float = 400.0  # weight on (u~ - u_r)^2 per V^2 (offset-free cost, README item 2)
    cost: str = "offset_free"  # offset_free | paper (the literal ||u~||_R)
    # lrmpc's stage cost tracks the nominal trajectory under its previewed w_bar_k, not
    # each stage's steady state (tube/stage_reference.py); mpc and rmpc hold w_bar and
    # keep the steady states (for a constant w_bar they are the same, up to rounding)
    stage_reference: str = "trajectory"  # trajectory | steady
    reference_input_weight: float = 1e-3  # rho of that fit (README, "The stage reference")
    initial_constraint: str = "rpi"  # rpi | inner | measured (Algorithm 1 step 4): rpi
    # lets x~_0 stay at x_r for any x - x_r in S, so the law there is the robust K
    # (docs/robustness.md)
    terminal: str = "polytope"  # polytope | equality | none
    # rmpc / lrmpc's ancillary gain K (control/robust_design.py)
    ancillary_rho_max: float = 0.95  # max spectral radius of A_i + B_i K at the vertices
    ancillary_harmonic_current_a: float = 100.0  # weight of |v / i_o| at 6 and 12 f_0 [A]
    # true constraints X, U
    v_max_pu: float = 1.85  # |v_d|, |v_q| <= v_max_pu * v_peak: the robust tube fits
    # (docs/robustness.md "The constraint set X")
    i_max_pu: float = 1.5  # |i_fd|, |i_fq| <= i_max_pu * i_peak
    u_polygon_sides: int = 8  # U: regular polygon inscribed in |u| <= V_dc / sqrt(3)
    # disturbance set W_1
    rmpc_w1_halfwidth_a: float = 60.0  # worst-case one-step load-current error [A]
    lrmpc_w1_floor_a: float = 10.0  # lower bound on the learned half-width [A] (robustness.md)
    lrmpc_use_revision_dmu: bool = True  # dmu of the per-offset means (see docs/gp.md)
    # lrmpc's preview (control/preview.py, docs/preview.md)
    lrmpc_preview: str = "auto"  # auto | periodic | gp | hold: the mean of the load current
    lrmpc_w1: str = "calibrated"  # calibrated | gp: W-hat_1 from realised errors or the GP band
    lrmpc_ripple_order: int = 6  # the dq current repeats at this multiple of f (6n +- 1)
    lrmpc_change_sigma: float = 8.0  # a load change: innovation > this many rms errors
    lrmpc_change_floor_a: float = 5.0  # ... and > this [A]
    lrmpc_min_skill: float = 0.5  # auto: a prediction only if its rms error <= this x hold's
    lrmpc_w1_window: int = 200  # realised errors kept for W-hat_1 [steps]
    lrmpc_w1_min_errors: int = 99  # before that many: the worst case (confidence 1 - 1/(n+1))
    # lrmpc's learned W_2 (control/model_error.py): L2 from the realised model error
    lrmpc_w2: str = "learned"  # learned | periodic (learned, and w_2 previewed) | design
    lrmpc_w2_window: int = 200  # realised model errors kept [steps]
    lrmpc_w2_min_errors: int = 99  # before that many: the design L2 (confidence 1 - 1/(n+1))
    lrmpc_w2_floor: float = 0.02  # smallest learned L2, as a fraction of the design L2
    lrmpc_w2_cap: float = 2.0  # largest learned L2, as a multiple of the design L2
    lrmpc_w2_preview_gain: float = 0.5  # lrmpc_w2 periodic: the share of w_2 previewed
    # lrmpc's estimate of the true filter's L_f, C_f (control/parameter_estimate.py):
    # beyond the paper, a recorded diagnostic, not used by the law (docs/preview.md 6)
    lrmpc_filter_estimate: bool = False
    lrmpc_filter_estimate_window: int = 400  # realised periods fitted [steps]
    lrmpc_filter_estimate_every: int = 200  # steps between two estimates
    # the filter of the controllers' model, relative to the DG's nominal R_f, L_f, C_f
    # (0: the nominal; a commissioning value, e.g. filter_estimate of an earlier run); the
    # box dR_rel.. is then around it (docs/preview.md section 7)
    model_dR_rel: float = 0.0
    model_dL_rel: float = 0.0
    model_dC_rel: float = 0.0
    # W_2 envelope (per unit of v_peak, i_peak)
    dR_rel: float = 0.1
    dL_rel: float = 0.2
    dC_rel: float = 0.1
    w2_load_current_pu: float = 0.35
    w2_reference_band_pu: float = 0.02
    w2_dv_pu: float = 0.01  # deviations from the steady state (the harmonic loads' ripple
    w2_di_pu: float = 0.005  # is larger: config/lrmpc_ripple_envelope.yaml)
    w2_du_pu: float = 0.01
    # the deviations of the W_2 whose tube K's search minimises (the tube itself is built on
    # w2_dv_pu, w2_du_pu): a wider tube envelope then keeps K's harmonic rejection
    ancillary_w2_dv_pu: float = 0.01
    ancillary_w2_du_pu: float = 0.01
    # integral correction of the reference (offset-free under dR, dL, dC)
    reference_integral_gain: float = 0.03
    # resonant compensation of the load's dq ripple (control/harmonic_compensation.py,
    # docs/harmonics.md): none | lrmpc | tube (rmpc and lrmpc; mpc has no ancillary K)
    harmonic_compensation: str = "lrmpc"
    harmonic_multiples: int = 2  # orders +-lrmpc_ripple_order n, n = 1..this (+-6, +-12)
    harmonic_gain: float = 0.005  # gamma per step (time constant 1 / gamma steps)
    harmonic_cap_pu: float = 0.1  # |u_h| <= this x v_peak; the QP plans in U shrunk by it
    # solver
    max_iter: int = 4000
    eps: float = 1e-5

    def __post_init__(self) -> None:
        choices = {
            "cost": ("offset_free", "paper"),
            "stage_reference": ("trajectory", "steady"),
            "initial_constraint": ("inner", "rpi", "measured"),
            "terminal": ("polytope", "equality", "none"),
            "lrmpc_preview": PREVIEW_MEANS,
            "lrmpc_w1": W1_MODES,
            "lrmpc_w2": W2_MODES,
            "harmonic_compensation": tuple(HARMONIC_COMPENSATION),
        }
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in choices:
                if v not in choices[f.name]:
                    raise ValueError(f"mpc.{f.name} must be one of {choices[f.name]}, got {v!r}")
            elif not isinstance(v, bool):
                _check_number(f.name, v)
        if self.horizon < 1 or int(self.horizon) != self.horizon:
            raise ValueError(f"mpc.horizon must be an integer >= 1, got {self.horizon!r}")
        if self.r_u <= 0:
            raise ValueError("mpc.r_u must be > 0")
        if self.reference_input_weight <= 0:
            raise ValueError("mpc.reference_input_weight must be > 0")
        if self.u_polygon_sides < 4:
            raise ValueError("mpc.u_polygon_sides must be >= 4")
        if not 0 < self.ancillary_rho_max < 1:
            raise ValueError("mpc.ancillary_rho_max must be in (0, 1)")
        if not 0 <= self.reference_integral_gain < 1:
            raise ValueError("mpc.reference_integral_gain must be in [0, 1)")
        if not 0 < self.harmonic_gain < 1:
            raise ValueError("mpc.harmonic_gain must be in (0, 1)")
        if self.harmonic_multiples < 1 or int(self.harmonic_multiples) != self.harmonic_multiples:
            raise ValueError("mpc.harmonic_multiples must be an integer >= 1")
        if not 0 < self.harmonic_cap_pu < 1:
            raise ValueError("mpc.harmonic_cap_pu must be in (0, 1)")
        if not 0 < self.lrmpc_w2_preview_gain <= 1:
            raise ValueError("mpc.lrmpc_w2_preview_gain must be in (0, 1]")
        self._check_filter_estimate()

    def _check_filter_estimate(self) -> None:
        for name, least in (
            ("lrmpc_filter_estimate_window", 3),
            ("lrmpc_filter_estimate_every", 1),
        ):
            v = getattr(self, name)
            if v < least or int(v) != v:
                raise ValueError(f"mpc.{name} must be an integer >= {least}, got {v!r}")
        if not self.lrmpc_filter_estimate:
            return
        if self.lrmpc_w2 == "design":
            raise ValueError(
                "mpc.lrmpc_filter_estimate needs mpc.lrmpc_w2: learned or periodic (it fits the "
                "realised periods that the learned W_2 scores)"
            )
        if not all(0 < b < 1 for b in (self.dR_rel, self.dL_rel, self.dC_rel)):
            raise ValueError("mpc.lrmpc_filter_estimate needs dR_rel, dL_rel, dC_rel in (0, 1)")

    @classmethod
    def from_settings(cls, settings: Mapping[str, Any]) -> TubeControllerConfig:
        """From the lrmpc node's flat parameters: keys ``mpc.<field>``."""
        prefix = "mpc."
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, v in settings.items():
            if not key.startswith(prefix):
                continue
            name = key[len(prefix) :]
            if name not in known:
                raise ValueError(f"unknown parameter {key!r}; known: mpc.{sorted(known)}")
            default = known[name].default
            if isinstance(default, bool):
                v = bool(v)
            elif isinstance(default, int):
                v = int(v)
            elif isinstance(default, float):
                v = float(v)
            values[name] = v
        return cls(**values)


def _check_number(name: str, v) -> None:
    """A numeric setting: finite and >= 0; the model filter's signed, in (-1, 1)."""
    ok = isinstance(v, (int, float)) and math.isfinite(v)
    if name in MODEL_FILTER_FIELDS:
        if not (ok and -1 < v < 1):
            raise ValueError(f"mpc.{name} must be a finite number in (-1, 1), got {v!r}")
    elif not (ok and v >= 0):
        raise ValueError(f"mpc.{name} must be a finite number >= 0, got {v!r}")


def model_filter(p: DGParameters, cfg: TubeControllerConfig) -> DGParameters:
    """The DG with the filter of the controllers' model: R_f, L_f, C_f of ``p`` times
    1 + mpc.model_dR_rel, model_dL_rel, model_dC_rel (``p`` itself when all are 0)."""
    theta = [getattr(cfg, name) for name in MODEL_FILTER_FIELDS]
    return filter_parameters(p, theta) if any(theta) else p


def input_polygon(u_max: float, sides: int) -> Polytope:
    """Regular polygon inscribed in the circle |u| <= u_max (the modulator's linear range)."""
    ang = (np.arange(sides) + 0.5) * 2 * np.pi / sides
    F = np.column_stack([np.cos(ang), np.sin(ang)])
    f = np.full(sides, u_max * math.cos(math.pi / sides))
    return Polytope(F, f)


def parametric_envelope_bound(p: DGParameters, cfg: TubeControllerConfig) -> np.ndarray:
    """L_2: per state, the largest |w_2| = |dA z + dB u + dE i_o| over the envelope.

    w_2 is the one-step prediction error of the nominal delay-augmented model against a
    filter with R_f, L_f, C_f off by up to dR_rel, dL_rel, dC_rel (every point of the
    3 x 3 x 3 grid of the parameter box: the ZOH matrices are not affine in them). z, u
    range over the operating envelope of the module docstring: the steady states
    (x_r, u_r) of every reference within ``w2_reference_band_pu`` of (v_peak, 0) and
    load current within ``w2_load_current_pu`` of i_peak, plus deviations of
    ``w2_dv_pu``, ``w2_di_pu``, ``w2_du_pu``. The maximum of a linear function over these
    boxes is exact (centre plus absolute spread).
    """
    nom = delay_augmented_model(p.R_f, p.L_f, p.C_f, p.omega_0, p.T_s, p.delay)
    Gxy, Gxw, Guy, Guw = steady_state_operator(nom)
    r_c = np.array([p.v_peak, 0.0])
    r_h = np.full(2, cfg.w2_reference_band_pu * p.v_peak)
    w_h = np.full(2, cfg.w2_load_current_pu * p.i_peak)
    dx_h = np.array(
        [cfg.w2_dv_pu * p.v_peak] * 2
        + [cfg.w2_di_pu * p.i_peak] * 2
        + [cfg.w2_du_pu * p.v_peak] * 2
    )
    du_h = np.full(2, cfg.w2_du_pu * p.v_peak)
    L2 = np.zeros(nom.n)
    grid = (-1.0, 0.0, 1.0)
    for sR, sL, sC in itertools.product(grid, grid, grid):
        R = p.R_f * (1 + sR * cfg.dR_rel)
        L = p.L_f * (1 + sL * cfg.dL_rel)
        C = p.C_f * (1 + sC * cfg.dC_rel)
        m = delay_augmented_model(R, L, C, p.omega_0, p.T_s, p.delay)
        dA, dB, dE = m.A - nom.A, m.B - nom.B, m.E - nom.E
        # z = Gxy r + Gxw w + dz, u = Guy r + Guw w + du  (steady state plus deviation)
        c_r = dA @ Gxy + dB @ Guy  # coefficient of r
        c_w = dA @ Gxw + dB @ Guw + dE  # coefficient of w
        centre = c_r @ r_c
        spread = np.abs(c_r) @ r_h + np.abs(c_w) @ w_h + np.abs(dA) @ dx_h + np.abs(dB) @ du_h
        L2 = np.maximum(L2, np.abs(centre) + spread)
    return L2


def search_envelope_bound(p: DGParameters, cfg: TubeControllerConfig) -> np.ndarray:
    """The L_2 whose tube K's search minimises: :func:`parametric_envelope_bound` at the
    deviations ``ancillary_w2_dv_pu``, ``ancillary_w2_du_pu`` (shipped: those of the tube).
    Searched for the ripple's wider envelope (config/lrmpc_ripple_envelope.yaml), K trades
    its harmonic rejection for a smaller tube (measured: THD +25 to +40 %); searched for
    the small-signal one, it keeps it, and the tube the controller builds, and the room it
    has to fit, are still those of ``w2_dv_pu``, ``w2_du_pu``."""
    return parametric_envelope_bound(
        p, replace(cfg, w2_dv_pu=cfg.ancillary_w2_dv_pu, w2_du_pu=cfg.ancillary_w2_du_pu)
    )


def state_box(p: DGParameters, cfg: TubeControllerConfig) -> Box:
    """X: |v_d|, |v_q| <= v_max_pu v_peak, |i_fd|, |i_fq| <= i_max_pu i_peak; u(k-1) free."""
    v_lim = cfg.v_max_pu * p.v_peak
    i_lim = cfg.i_max_pu * p.i_peak
    return Box(
        np.array([-v_lim, -v_lim, -i_lim, -i_lim, -np.inf, -np.inf]),
        np.array([v_lim, v_lim, i_lim, i_lim, np.inf, np.inf]),
    )


def voltage_room(p: DGParameters, cfg: TubeControllerConfig) -> float:
    """The room between the voltage reference v_peak and X on v_d [V]: what the tube's
    v_d support has to fit in."""
    return (cfg.v_max_pu - 1.0) * p.v_peak


def stage_weights(cfg: TubeControllerConfig) -> tuple[list[float], list[float]]:
    """The diagonals of Q (on [v, i_f, u(k-1)]) and R."""
    return [cfg.q_v] * 2 + [cfg.q_i] * 2 + [cfg.q_u_prev] * 2, [cfg.r_u] * 2


def ancillary_gain(
    p: DGParameters,
    cfg: TubeControllerConfig,
    room_share: float | None = TUBE_ROOM_SHARE,
):
    """rmpc / lrmpc's robust ancillary gain K for the DG ``p`` (its model's filter) over
    the box: the search minimises the tube of W_1 (``rmpc_w1_halfwidth_a``) and the W_2 of
    :func:`search_envelope_bound`, and keeps rmpc's design tube (W_2 of
    :func:`parametric_envelope_bound`: ``RobustGain.room_support``) inside ``room_share``
    of :func:`voltage_room` (None: unconstrained; control/robust_design.py)."""
    return robust_ancillary_gain(*_ancillary_design(p, cfg, room_share))


def ancillary_design_key(
    p: DGParameters,
    cfg: TubeControllerConfig,
    room_share: float | None = TUBE_ROOM_SHARE,
) -> str:
    """The key in the design table of :func:`ancillary_gain`'s design (nothing searched)."""
    return robust_design_key(*_ancillary_design(p, cfg, room_share))


def _ancillary_design(p: DGParameters, cfg: TubeControllerConfig, room_share) -> tuple:
    """The arguments of :func:`robust_ancillary_gain` for rmpc / lrmpc's K."""
    Q_diag, R_diag = stage_weights(cfg)
    limit = None if room_share is None else room_share * voltage_room(p, cfg)
    return (
        p,
        (cfg.dR_rel, cfg.dL_rel, cfg.dC_rel),
        search_envelope_bound(p, cfg),
        cfg.rmpc_w1_halfwidth_a,
        cfg.ancillary_harmonic_current_a,
        cfg.ancillary_rho_max,
        Q_diag,
        R_diag,
        limit,
        parametric_envelope_bound(p, cfg),
    )


class MicrogridTubeController:
    """mpc / rmpc / lrmpc for one DG; ``step(ControllerInput) -> ControllerOutput``.

    ``mpc`` is the :class:`TubeMPC` on the delay-augmented nominal model with the state
    box X, the input polygon U and, for rmpc / lrmpc, W = E W_1 (+) W_2 (W_1 the
    worst-case box of ``rmpc_w1_halfwidth_a``, W_2 bounded by :attr:`L2`).

    Every step reports ``extra["w_inside"]``: whether the disturbance realised over the
    previous period was inside the set the tube was built for (:meth:`_w_inside`).
    """

    def __init__(self, kind: str, params: DGParameters, config: TubeControllerConfig | None = None):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.name = kind
        self.config = cfg = config or TubeControllerConfig()
        #: the DG as the model sees it: its nominal filter moved by mpc.model_d*_rel
        self.params = params = model_filter(params, cfg)
        self.N = int(cfg.horizon)
        self.model = delay_augmented_model(
            params.R_f, params.L_f, params.C_f, params.omega_0, params.T_s, params.delay
        )
        #: the ripple input's bound [V] (0: no compensation); the QP plans in U (-) that ball
        self.harmonic_cap = 0.0
        if kind in HARMONIC_COMPENSATION[cfg.harmonic_compensation]:
            self.harmonic_cap = cfg.harmonic_cap_pu * params.v_peak
        sides = int(cfg.u_polygon_sides)
        self.u_set = input_polygon(
            params.u_max - self.harmonic_cap / math.cos(math.pi / sides), sides
        )
        self.L2 = parametric_envelope_bound(params, cfg)
        self._l2_rows = [i for i, v in enumerate(self.L2.tolist()) if v > 0]
        w1 = np.full(2, cfg.rmpc_w1_halfwidth_a)
        #: W = E W_1 (+) W_2 of rmpc's tube (lrmpc replaces W_1 per step); mpc is
        #: compared with it too (same model and feed-forward), without a tube
        self.disturbance = BoxDisturbance(w1_halfwidths=w1, L2=self.L2)
        self._w_test = self.disturbance.membership(self.model.E)
        # [A B E]: the one product of _w_inside (_use_extended picks this or the extended)
        self._ABE_plain = np.hstack([self.model.A, self.model.B, self.model.E])
        Q_diag, R_diag = stage_weights(cfg)
        #: rmpc / lrmpc: the robust ancillary gain (P = Lyapunov of K); mpc: None (LQR)
        self.ancillary = None if kind == "mpc" else ancillary_gain(params, cfg)
        options = TubeMPCOptions(
            tube=kind != "mpc",
            K=None if self.ancillary is None else self.ancillary.K,
            initial_constraint=cfg.initial_constraint,
            terminal=cfg.terminal,
            cost=cfg.cost,
            stage_reference=cfg.stage_reference if kind == "lrmpc" else "steady",
            reference_input_weight=cfg.reference_input_weight,
            max_iter=int(cfg.max_iter),
            eps_abs=cfg.eps,
            eps_rel=cfg.eps,
        )
        constraints = Constraints(x=state_box(params, cfg), u=self.u_set)
        Q, R = np.diag(Q_diag), np.diag(R_diag)
        disturbance = self.disturbance if kind != "mpc" else None
        self._mpc_plain = TubeMPC(self.model, constraints, disturbance, self.N, Q, R, options)
        #: lrmpc_w2 periodic: a second QP whose nominal model's disturbance input is
        #: [w_1; d], d the previewed model error of the rows v_d .. i_fq (generators of zero
        #: width in W_1); a DG whose first step is under droop uses the plain one (_start)
        self._mpc_extended = None
        if kind == "lrmpc" and cfg.lrmpc_w2 == "periodic":
            rows = np.zeros((self.model.n, PREVIEWED_ROWS))
            rows[:PREVIEWED_ROWS] = np.eye(PREVIEWED_ROWS)
            model = replace(self.model, E=np.hstack([self.model.E, rows]))
            w = BoxDisturbance(
                w1_halfwidths=np.concatenate([w1, np.zeros(PREVIEWED_ROWS)]), L2=self.L2
            )
            self._mpc_extended = TubeMPC(model, constraints, w, self.N, Q, R, options)
            # [A B E_ext]: _w_inside subtracts the previewed d_0 with w_bar_0
            self._ABE_extended = np.hstack([model.A, model.B, model.E])
        self._harmonic_gains = None
        if self.harmonic_cap > 0:
            orders = compensated_orders(cfg.lrmpc_ripple_order, cfg.harmonic_multiples)
            m, K = self.model, self.ancillary.K
            self._harmonic_gains = {
                h: sequence_gain(m.A, m.B, K, h, params.omega_0, params.T_s) for h in orders
            }
        #: W-hat_1 half-widths equal to rmpc's worst case (a step on the design W)
        self._w1_worst = w1.tolist()
        A_c, _, E_c = continuous_matrices(params.R_f, params.L_f, params.C_f, params.omega_0)
        self._preview_args = (
            A_c,
            E_c,
            params.T_s,
            self.N,
            cfg,
        )
        self.reset()
        if options.solver == "daqp":
            self._warm_up()

    def _warm_up(self) -> None:
        """One command on a made-up sample (the plant at its reference, no load), then
        everything as before it: the first real command finds numpy's and DAQP's first-call
        work done (measured on single-dg-harmonic, three A/B pairs: the first command
        2.6-3.0 -> 1.6-2.2 times a steady one's, about 100-150 us less; it still solves from
        an empty active set and computes the first steady state). DAQP's next solve starts
        from an empty active set, as a new workspace's does, so the run is the same bit for
        bit (the golden runs). Not with OSQP, whose iterates a solve would leave behind."""
        p = self.params
        r = np.array([p.v_peak, 0.0])
        sample = ControllerInput(0, 0.0, np.array([p.v_peak, 0.0, 0.0, 0.0]), np.zeros(2), r, None)
        self.command(sample)
        self.finish_step()
        self.reset()

    def reset(self) -> None:
        self._use_extended(self._mpc_extended is not None)
        for mpc in (self._mpc_plain, self._mpc_extended):
            if mpc is not None:
                mpc.reset()
        self._u_prev: np.ndarray | None = None
        self._r_corr = np.zeros(2)
        self._last_step: tuple | None = None  # (z, u, w_bar_0, W_1 half-widths) of k-1
        self._unfinished: tuple | None = None  # the last command's data for finish_step
        self._preview = Preview(*self._preview_args) if self.name == "lrmpc" else None
        self._model_error = self._learned_w2() if self.name == "lrmpc" else None
        self._w2_preview = None
        if self._mpc_extended is not None:
            c = self.config
            self._w2_preview = ModelErrorPreview(
                self.N,
                self.params.T_s,
                int(c.lrmpc_ripple_order),
                self.L2,
                int(c.lrmpc_w2_window),
                int(c.lrmpc_w2_min_errors),
                float(c.lrmpc_w2_floor),
                float(c.lrmpc_w2_cap),
                float(c.lrmpc_w2_preview_gain),
            )
        self._filter_estimator = None
        cfg = self.config
        if self.name == "lrmpc" and cfg.lrmpc_filter_estimate:
            self._filter_estimator = FilterParameterEstimator(
                self.params,
                (cfg.dR_rel, cfg.dL_rel, cfg.dC_rel),
                int(cfg.lrmpc_filter_estimate_window),
            )
            self._filter_estimate = self._filter_estimator.estimate()
            self._change_k = -(10**9)  # the step of the last load change
        self._harmonic = None
        if self._harmonic_gains is not None:
            self._harmonic = HarmonicCompensator(
                self._harmonic_gains, cfg.harmonic_gain, self.harmonic_cap, self.params.T_s
            )

    def _learned_w2(self) -> RealisedModelErrorBound | None:
        """lrmpc's learned L2 (control/model_error.py), None with ``lrmpc_w2: design``."""
        c = self.config
        if c.lrmpc_w2 == "design":
            return None
        m = self.model
        return RealisedModelErrorBound(
            m.A,
            m.B,
            m.E,
            self.L2,
            int(c.lrmpc_w2_window),
            int(c.lrmpc_w2_min_errors),
            float(c.lrmpc_w2_floor),
            float(c.lrmpc_w2_cap),
        )

    def _disturbance(self, inp: ControllerInput, i_o: np.ndarray):
        """(w_bar (N, 2), W-hat_1 half-widths or None, recorded extras): lrmpc's preview
        (control/preview.py), for mpc / rmpc the measured i_o(k) held over the horizon."""
        if self._preview is None:
            return np.tile(i_o, (self.N, 1)), None, {}
        f_hz = inp.frame_omega(self.params.omega_0) / (2 * math.pi)
        step = self._preview.predict(inp.k, i_o, f_hz, inp.estimate)
        self._last_preview = step
        hw_d, hw_q = step.halfwidths.tolist()
        extra = {
            "predicted": float(step.predicted),
            "preview_mean": float(CANDIDATES.index(step.mean)),
            "w1_halfwidth_d": hw_d,
            "w1_halfwidth_q": hw_q,
        }
        return step.w_bar, step.halfwidths, extra

    def _reference(self, r: np.ndarray, v: np.ndarray) -> np.ndarray:
        """r_eff = r + g sum_j (r - v(j)): the slow integral correction (module docstring)."""
        gain = self.config.reference_integral_gain
        if gain > 0:
            self._r_corr = self._r_corr + gain * (r - v)
        return r + self._r_corr

    def make_step(self, inp: ControllerInput) -> ControllerOutput:
        """:meth:`command`, then :meth:`finish_step`: the whole step, its output complete."""
        out = self.command(inp)
        self.finish_step()
        return out

    def command(self, inp: ControllerInput) -> ControllerOutput:
        """The command u(k): everything it depends on, and nothing else (the deadline's
        path; ``step_time_us`` times it). What only the record or later steps use waits
        for :meth:`finish_step` (call it once the command is sent; the next command calls
        it if it was not): it completes this output's ``margins`` and ``extra``
        (``w_inside``, ``w1_inside``, ``design_w``, ...) in place."""
        if self._unfinished is not None:
            self.finish_step()
        t0 = time.perf_counter()
        x = check_finite_vector("x", inp.x, 4)
        i_o = check_finite_vector("i_o", inp.i_o, 2)
        r = check_finite_vector("r", inp.r, 2)
        if self._u_prev is None:  # first sample: assume the plant sits at its steady state
            self._start(inp)
            w0 = np.concatenate([i_o, np.zeros(PREVIEWED_ROWS)]) if self._w2_extended else i_o
            _, u0 = self.mpc.steady_state(r, w0)
            self._u_prev = np.asarray(u0, dtype=float)
        z = np.concatenate([x, self._u_prev])
        r_eff = self._reference(r, x[:2])
        w_seq, halfwidths, extra = self._disturbance(inp, i_o)
        l2 = self._learned_l2(inp.k, z, extra)
        if self._w2_extended:
            w_seq, halfwidths, l2 = self._preview_w2(inp, w_seq, halfwidths, l2, extra)
        res = self.mpc.make_step(z, r_eff, w_seq, halfwidths, l2)
        u = np.asarray(res.u, dtype=float)
        if self._harmonic is not None:
            u_h = self._harmonic.make_step(r - x[:2], inp.frame_omega(self.params.omega_0))
            u = u + u_h
            extra["u_harmonic"] = u_h
        self._u_prev = u
        if self._model_error is not None:
            self._model_error.applied(inp.k, u)
        margins: dict[str, float] = {}
        self._unfinished = (inp.k, z, u, w_seq, halfwidths, l2, res, margins, extra)
        return ControllerOutput(
            u=u,
            status=res.status.value,
            step_time_us=(time.perf_counter() - t0) * 1e6,
            qp_time_us=float(res.qp_time_us),
            qp_iterations=int(res.iterations),
            margins=margins,
            extra=extra,
        )

    def finish_step(self) -> None:
        """After the last :meth:`command`: score what it learned (lrmpc's W-hat_1 errors
        of step k-2, :meth:`Preview.finish_step`), test w(k-1) in W, and complete the
        output's diagnostics; ``extra['post_step_us']`` times it. Nothing of it changes
        u(k): the sets it updates are used from step k+1 on."""
        if self._unfinished is None:
            return
        t0 = time.perf_counter()
        k, z, u, w_seq, halfwidths, l2, res, margins, extra = self._unfinished
        self._unfinished = None
        extra["w_inside"] = self._w_inside(z)
        self._last_step = (z, u, w_seq[0].copy(), halfwidths, l2)
        if self._preview is not None:  # lrmpc
            extra["w1_inside"] = self._preview.finish_step()
            # this step's W is rmpc's whole design set
            extra["design_w"] = float(l2 is None and halfwidths[:2].tolist() == self._w1_worst)
        extra["r_corr_d"] = float(self._r_corr[0])
        extra["r_corr_q"] = float(self._r_corr[1])
        margins.update(self._margins(res))
        if self._filter_estimator is not None:
            self._estimate_filter(k, extra)
        extra["post_step_us"] = (time.perf_counter() - t0) * 1e6

    def _estimate_filter(self, k: int, extra: dict) -> None:
        """``mpc.lrmpc_filter_estimate``: give the estimator the period the learned W_2
        scored at step k, unless a load change lies within its interpolant (a change at
        k, k-1 or k-2: the samples j-1..j+2 of period j = k-2 straddle it), and every
        ``lrmpc_filter_estimate_every`` steps estimate; record the latest estimate
        theta = (dR/R, dL/L, dC/C) and its standard deviations."""
        if self._last_preview.change:
            self._change_k = k
        period = self._model_error.last_period
        if period is not None and k - self._change_k > 2:
            self._filter_estimator.add(*period)
        if k > 0 and k % int(self.config.lrmpc_filter_estimate_every) == 0:
            self._filter_estimate = self._filter_estimator.estimate()
        est = self._filter_estimate
        extra["filter_theta"] = est.theta
        extra["filter_std"] = est.std

    def _use_extended(self, on: bool) -> None:
        """The QP of the steps to come: the extended one (lrmpc_w2 periodic) or the plain."""
        self._w2_extended = on
        self.mpc = self._mpc_extended if on else self._mpc_plain
        self._ABE = self._ABE_extended if on else self._ABE_plain

    def _start(self, inp: ControllerInput) -> None:
        """The first step of a run: lrmpc_w2 periodic previews w_2 only for a DG whose
        frame is its own. Under droop (a frame speed given) the plain QP runs the whole run,
        bit for bit the learned setting's: behind lines, in parallel with other DGs, w_2
        holds the network's answer to the DG's own voltage, and previewed it excited the
        droop networks (docs/preview.md section 8)."""
        if self._w2_extended and inp.omega is not None:
            self._use_extended(False)

    def _preview_w2(self, inp, w_seq, halfwidths, l2, extra: dict):
        """lrmpc_w2 periodic: (w_seq, halfwidths, L2) extended by the previewed model error
        d (zeros while there is none) and its zero-width W_1 generators; L2 the residual's
        bound where the preview is used."""
        f_hz = inp.frame_omega(self.params.omega_0) / (2 * math.pi)
        d, l2_residual = self._w2_preview.make_step(
            inp.k, self._model_error.last_error, self._last_preview.change, f_hz
        )
        # the preview only where its residual's set is the smaller one (relative to the
        # design L2, summed over the rows): both are scored every step, used or not
        use = d is not None and self._relative_size(l2_residual) < self._relative_size(l2)
        extra["w2_previewed"] = float(use)
        if not use:
            d = np.zeros((self.N, PREVIEWED_ROWS))
        else:
            l2 = l2_residual
            extra["w2_halfwidth_v_d"] = float(l2[0])
        w_seq = np.hstack([w_seq, d])
        halfwidths = np.concatenate([halfwidths, np.zeros(PREVIEWED_ROWS)])
        return w_seq, halfwidths, l2

    def _relative_size(self, l2: np.ndarray | None) -> float:
        """sum_i L2_i / L2_design,i over the rows with a design width (None: the design)."""
        if l2 is None:
            return float(len(self._l2_rows))
        return sum(l2[i] / self.L2[i] for i in self._l2_rows)

    def _learned_l2(self, k: int, z: np.ndarray, extra: dict) -> np.ndarray | None:
        """The learned L2 of step k (None: the design one), recorded in ``extra``."""
        if self._model_error is None:
            return None
        step = self._last_preview
        l2 = self._model_error.make_step(k, z, step.w_bar_true_km2, step.change)
        extra["w2_halfwidth_v_d"] = float(self.L2[0] if l2 is None else l2[0])
        return l2

    def _w_inside(self, z: np.ndarray) -> float:
        """1.0 if the disturbance realised over the last period,
        w = z(k) - (A z(k-1) + B u(k-1) + E w_bar_0(k-1)) in the controller's model, lies
        in the set W of that step (lrmpc: its learned W-hat; rmpc and mpc: the design W),
        else 0.0; NaN at the first step. z(k) = [x_t(k); u(k-1)], so the stored-input
        rows of w are exactly 0."""
        if self._last_step is None:
            return math.nan
        z0, u0, w_bar, halfwidths, l2 = self._last_step
        w = z - self._ABE @ np.concatenate([z0, u0, w_bar])
        if halfwidths is not None and self._w2_extended:
            halfwidths = halfwidths[:2]  # the previewed d has no width: subtracted above
        return float(self._w_test.contains(w, halfwidths, l2))

    def _margins(self, res) -> dict[str, float]:
        """Tightening per state row (v_d, v_q, i_fd, i_fq) and the largest of the input
        rows, original units; empty without a tube."""
        if not self.mpc.design.tube:
            return {}
        # Python floats from tolist(): cheaper than numpy scalars for a handful of rows
        margins = dict(zip(STATE_ROWS, res.margins_x.tolist(), strict=True))
        margins_u = res.margins_u.tolist()
        if margins_u:
            margins["u"] = max(margins_u)
        return margins
