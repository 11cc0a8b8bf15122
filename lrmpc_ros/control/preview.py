"""The load-current preview of the MPC: w_bar (N, 2) and the half-widths of W-hat_1(k).

ROS-free; one :class:`Preview` per controller, ``make_step`` once per control step.

**Samples to intervals.** The model's disturbance w_bar_j is held over the interval
[t_{k+j}, t_{k+j+1}) (eq. (ModelDisc), the delay-augmented model of
:func:`lrmpc_ros.model.delay_augmented_model`: the 202 us delay shifts only the command;
the load current acts over the whole period, E = Gamma_E(T_s)). The preview gives
samples s_{-1} = i_o(k-1), s_0 = i_o(k) and predictions s_1..s_{N+1}. Over interval j
the current is the cubic through s_{j-1}..s_{j+2}, and w_bar_j is the constant current
whose capacitor-voltage response over the interval is closest to the cubic's (L2 over
the interval, :func:`voltage_matching_map`: exact, one matrix exponential): a ZOH
current cannot reproduce the whole 4-state effect of a varying one, and the voltage
over the interval is what the THD measures. Measured on single-dg-harmonic (lrmpc,
periodic mean): trapezoid of the samples 2.32 %, exact time average of the cubic
2.05 %, least squares on the end state 2.02 %, this map 1.94 % (docs/preview.md). The
whole conversion is one precomputed linear map (:class:`ZOHInterpolation`).

**The mean.** ``periodic`` (default): the dq load current of a three-phase load with the
characteristic harmonics 6n +- 1 repeats with the period 1 / (6 f) of the frame
frequency f; s_h = the cubic interpolation of the measured current one period earlier
(:class:`PeriodicPredictor`). ``gp``: the GP mean mu* (eq. (posteriorfun)), computed from
the samples up to k - 1 (offsets 2..N+2 are the instants k+1..k+N+1). Right after a
load change (a sample further than ``lrmpc_change_sigma`` running rms errors from its
prediction, and at least ``lrmpc_w1_floor_a``), the samples before the change are no
longer used: an offset whose interpolation would need them is held at i_o(k).

**W-hat_1** (eq. (distsethat)), ``lrmpc_w1``:

* ``calibrated`` (default): the largest realised interval-0 error
  |w_bar_0(true) - w_bar_0| of the last ``lrmpc_w1_window`` steps, per axis
  (:class:`RealisedErrorBound`). For exchangeable errors the next one exceeds the largest
  of n earlier ones with probability 1/(n+1): the set is used once n >= ``lrmpc_w1_min_errors``
  errors of the current regime are in (confidence 1 - 1/(n+1)); before that, and while
  any offset is held, it is the worst-case W_1 of rmpc. The GP's band is not used: it
  measures the GP's own error, not the error of the mean the controller uses.
* ``gp``: the paper's chi-square radius of the GP band plus Delta mu (or its revision,
  ``lrmpc_use_revision_dmu``), for the GP mean.

Both are clipped to [``lrmpc_w1_floor_a``, ``rmpc_w1_halfwidth_a``].

**Coverage.** The realised error of interval 0 of step k needs i_o(k+1) and i_o(k+2):
step k+2 scores it against the half-widths used at k (``w1_inside``: 1.0 inside, 0.0
outside, nan when step k-2 had no learned set).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from lrmpc_ros.control.window_max import WindowMax

#: the cubic's nodes on the interval [0, 1], in sampling periods
CUBIC_NODES = (-1.0, 0.0, 1.0, 2.0)
PREVIEW_MEANS = ("auto", "ar", "periodic", "gp", "hold")
CANDIDATES = ("ar", "periodic", "gp", "hold")
W1_MODES = ("calibrated", "gp")


def cubic_weights(tau: float) -> np.ndarray:
    """Lagrange weights of the cubic through the nodes -1, 0, 1, 2 (CUBIC_NODES),
    evaluated at tau."""
    return np.array(cubic_weight_values(tau))


def cubic_weight_values(tau: float) -> tuple[float, float, float, float]:
    """:func:`cubic_weights` as Python floats (a step scales arrays by them: no array)."""
    a, b, c, d = tau + 1.0, tau, tau - 1.0, tau - 2.0
    return (-b * c * d / 6.0, a * c * d / 2.0, -a * b * d / 2.0, a * b * c / 6.0)


def _interpolant_system(A_c: np.ndarray, E_c: np.ndarray, T_s: float):
    """(M, X, L, Z): the filter driven by the cubic as one LTI system xi' = M xi.

    xi = [x, y_0, y_1, y_2, y_3] with y_0 = const and y_p' = y_{p-1} / T_s, so that
    y_3(0) = c gives the constant current c and x' = A_c x + E_c y_3 (Van Loan's chain
    of integrators). X selects x from xi; L[m] (dim, q) is the initial xi of the Lagrange
    polynomial of node m (CUBIC_NODES, in sampling periods), Z of a constant current.
    """
    A_c = np.asarray(A_c, dtype=float)
    E_c = np.asarray(E_c, dtype=float)
    n = A_c.shape[0]
    if A_c.shape != (n, n) or E_c.ndim != 2 or E_c.shape[0] != n:
        raise ValueError(f"A_c must be square and E_c have {n} rows; got {A_c.shape}, {E_c.shape}")
    if not (math.isfinite(T_s) and T_s > 0):
        raise ValueError(f"T_s must be finite and > 0, got {T_s!r}")
    q = E_c.shape[1]
    dim = n + 4 * q
    M = np.zeros((dim, dim))
    M[:n, :n] = A_c
    M[:n, n + 3 * q :] = E_c
    for p in range(1, 4):
        M[n + p * q : n + (p + 1) * q, n + (p - 1) * q : n + p * q] = np.eye(q) / T_s
    # y_{3-p}(0) = p! I gives y_3 = tau^p, tau = t / T_s
    mono = []
    for p in range(4):
        xi = np.zeros((dim, q))
        xi[n + (3 - p) * q : n + (4 - p) * q] = math.factorial(p) * np.eye(q)
        mono.append(xi)
    L = np.zeros((4, dim, q))
    for m, xm in enumerate(CUBIC_NODES):
        roots = [x for x in CUBIC_NODES if x != xm]
        c = np.polynomial.polynomial.polyfromroots(roots) / np.prod([xm - x for x in roots])
        L[m] = sum(c[p] * mono[p] for p in range(4))
    X = np.hstack([np.eye(n), np.zeros((n, 4 * q))])
    return M, X, L, mono[0]


def interpolant_response(A_c: np.ndarray, E_c: np.ndarray, T_s: float) -> np.ndarray:
    """G (4, n, q): the state at T_s of dx/dt = A_c x + E_c i(t), x(0) = 0, for i(t) the
    cubic through the samples s_{-1}, s_0, s_1, s_2 (at t = -T_s, 0, T_s, 2 T_s) is
    sum_m G[m] s_{m-1}. Exact: one matrix exponential."""
    M, X, L, _ = _interpolant_system(A_c, E_c, T_s)
    F = expm(M * T_s)
    return np.stack([X @ F @ L[m] for m in range(4)])


def voltage_matching_map(A_c: np.ndarray, E_c: np.ndarray, T_s: float) -> np.ndarray:
    """H (4, q, q): w_bar = sum_m H[m] s_{m-1} is the constant current whose capacitor
    voltage response over the interval is closest to the cubic's, in L2 over [0, T_s]:

        w_bar = argmin_w int_0^T_s || v_w(t) - v_i(t) ||^2 dt    (x(0) = 0 for both)

    The Gram matrix int_0^T e^{M' t} X' C' C X e^{M t} dt of the interpolant system is
    one matrix exponential (Van Loan 1978). A constant current maps to itself.
    """
    M, X, L, Z = _interpolant_system(A_c, E_c, T_s)
    dim = M.shape[0]
    C = X[:2]  # v_d, v_q
    vl = np.zeros((2 * dim, 2 * dim))
    vl[:dim, :dim] = -M.T
    vl[:dim, dim:] = C.T @ C
    vl[dim:, dim:] = M
    F = expm(vl * T_s)
    gram = F[dim:, dim:].T @ F[:dim, dim:]
    normal = Z.T @ gram @ Z
    return np.stack([np.linalg.solve(normal, Z.T @ gram @ L[m]) for m in range(4)])


class ZOHInterpolation:
    """The linear map from the samples s_{-1}..s_{N+1} (N+3, q) to w_bar (N, q)."""

    def __init__(self, H: np.ndarray, N: int):
        q = H.shape[1]
        self.N = N
        self.H = H
        M = np.zeros((N * q, (N + 3) * q))
        for j in range(N):
            for m in range(4):
                M[j * q : (j + 1) * q, (j + m) * q : (j + m + 1) * q] = H[m]
        self.matrix = M

    def __call__(self, samples: np.ndarray) -> np.ndarray:
        return (self.matrix @ samples.reshape(-1)).reshape(self.N, -1)

    def interval(self, four_samples: np.ndarray) -> np.ndarray:
        """w_bar of one interval from s_{-1}, s_0, s_1, s_2 (4, q)."""
        return np.einsum("mab,mb->a", self.H, four_samples)


class SampleHistory:
    """The measured load current of the current regime: the samples since the last
    change (or the start), at most ``length`` of them, by time index."""

    def __init__(self, length: int, q: int = 2):
        self.length = length
        self._buf = np.zeros((2 * length, q))  # each sample twice: every span is a slice
        self.k_last: int | None = None
        self.k_regime: int | None = None  # first sample of the current regime

    def push(self, k: int, value: np.ndarray) -> None:
        if self.k_last is None or k != self.k_last + 1:
            self.k_regime = k  # the first sample, or a jump in the time index
        i = k % self.length
        self._buf[i] = value
        self._buf[i + self.length] = value
        self.k_last = k

    def restart(self, k: int) -> None:
        """A change at k: the samples before k no longer describe the load."""
        self.k_regime = k

    def has(self, first: int, last: int) -> bool:
        """Whether the samples first..last are all of the current regime and stored."""
        return (
            self.k_last is not None
            and first >= self.k_regime
            and last <= self.k_last
            and first > self.k_last - self.length
        )

    def span(self, first: int, count: int) -> np.ndarray:
        """The samples first..first+count-1 (a view; count <= length)."""
        i = first % self.length
        return self._buf[i : i + count]

    def cubic(self, first: int, count: int, fraction: float) -> np.ndarray:
        """(count, q): the cubic through the samples at first + 1 + j + ``fraction``,
        j = 0..count-1 (each from the samples first + j .. first + j + 3): one 4-tap filter,
        since every point has the same fraction."""
        w0, w1, w2, w3 = cubic_weight_values(fraction)
        seg = self.span(first, count + 3)
        m = count
        return w0 * seg[:m] + w1 * seg[1 : m + 1] + w2 * seg[2 : m + 2] + w3 * seg[3:]


class PeriodicPredictor:
    """s_h = i_o(k + h - P) by the cubic through the neighbouring samples, P = 1 / (order
    f T_s) samples (f: the frame frequency); the one-step innovation of each new sample
    against its own periodic prediction detects load changes."""

    def __init__(
        self,
        N: int,
        T_s: float,
        order: int,
        change_sigma: float,
        change_floor: float,
        change_start: float,
    ):
        self.N = N
        self.T_s = T_s
        self.order = order
        self.change_sigma = change_sigma
        self.change_floor = change_floor
        self.history = SampleHistory(128)
        self._ms_start = [(change_start / change_sigma) ** 2] * 2
        self._ms_innovation = self._ms_start  # running mean square of the innovation, d / q

    def lag(self, f_hz: float) -> float:
        return 1.0 / (self.order * f_hz * self.T_s)

    def _periodic(self, t: float) -> list[float] | None:
        """The cubic interpolation of the stored samples at (fractional) index t, per
        axis (Python floats: two axes, every step)."""
        i0 = math.floor(t)
        if not self.history.has(i0 - 1, i0 + 2):
            return None
        w0, w1, w2, w3 = cubic_weight_values(t - i0)
        a, b, c, d = self.history.span(i0 - 1, 4).tolist()
        return [w0 * a[j] + w1 * b[j] + w2 * c[j] + w3 * d[j] for j in (0, 1)]

    def _is_change(self, k: int, i_o: np.ndarray, lag: float) -> bool:
        """Whether i_o(k) lies further than ``change_sigma`` running rms innovations
        (and ``change_floor``) from its periodic prediction. The mean square starts each
        regime at the worst case, (change_start / change_sigma)^2 (the first periods of a
        regime still carry the transient and the hold's different voltage), and follows
        the innovations with a memory of ~20 steps, each capped at 4 times the running
        value, so that slow growth is followed while a jump stands out."""
        predicted = self._periodic(k - lag)
        if predicted is None:
            return False
        # two axes as Python floats: cheaper than numpy on 2-vectors, every step
        ms = self._ms_innovation
        err2 = [(a - b) ** 2 for a, b in zip(i_o.tolist(), predicted, strict=True)]
        floor2 = self.change_floor**2
        sigma2 = self.change_sigma**2
        if any(e > max(sigma2 * m, floor2) for e, m in zip(err2, ms, strict=True)):
            self._ms_innovation = self._ms_start
            return True
        self._ms_innovation = [
            m + 0.05 * (min(e, 4.0 * m) - m) for e, m in zip(err2, ms, strict=True)
        ]
        return False

    def make_step(self, k: int, i_o: np.ndarray, f_hz: float) -> tuple[np.ndarray, bool, bool]:
        """(s_{-1}..s_{N+1} (N+3, 2), whether any offset is held at i_o(k), change at k)."""
        lag = self.lag(f_hz)
        hist = self.history
        change = self._is_change(k, i_o, lag) if hist.k_last == k - 1 else False
        hist.push(k, i_o)
        if change:
            hist.restart(k)
        N = self.N
        s = np.empty((N + 3, 2))
        s[0] = hist.span(k - 1, 1)[0] if hist.has(k - 1, k - 1) else i_o
        s[1] = i_o
        # offset h interpolates at k + h - lag: the same fraction for every h, so the
        # predictions are one 4-tap filter over the samples first..first+N+3 (all <= k
        # while lag > N + 2)
        t1 = k + 1 - lag
        first = math.floor(t1) - 1
        if not N + 3 <= lag <= hist.length - N - 5:
            s[2:] = i_o
            return s, True, change
        n_held = min(max(hist.k_regime - first, 0), N + 1)  # offsets needing older samples
        m = N + 1 - n_held
        if n_held:
            s[2 : 2 + n_held] = i_o
        if m:
            s[2 + n_held :] = hist.cubic(first + n_held, m, t1 - math.floor(t1))
        return s, n_held > 0, change


class ARPredictor:
    """s_h by an autoregressive model of the current regime: per axis
    y(t) = c + sum_i phi_i y(t-i), i = 1..order, fitted by least squares to the last
    ``n_fit`` samples every ``refit`` steps; the forecasts of offsets 1..N+1 are one
    precomputed matrix (rows of the companion matrix's powers) applied to the last
    ``order`` samples, so a step costs one small product and a refit two least squares."""

    def __init__(self, N: int, order: int = 12, n_fit: int = 96, refit: int = 48):
        self.N = N
        self.order = order
        self.n_fit = n_fit
        self.refit = refit
        self._F: np.ndarray | None = None  # (2, N+1, order+1)
        self._fitted_k: int | None = None

    def restart(self) -> None:
        self._F = None

    def _fit(self, k: int, history: SampleHistory) -> np.ndarray:
        p, n = self.order, self.n_fit
        y = history.span(k - n - p + 1, n + p)
        F = np.zeros((2, self.N + 1, p + 1))
        # the regressors of both axes at once: lags[a, t, i] = y(t - 1 - i) on axis a
        lags = np.stack([y[p - 1 - i : n + p - 1 - i] for i in range(p)], axis=-1).transpose(
            1, 0, 2
        )
        X = np.concatenate([lags, np.ones((2, n, 1))], axis=2)  # (2, n, p + 1)
        G = X.transpose(0, 2, 1) @ X
        b = np.einsum("ati,ta->ai", X, y[p:])
        # normal equations with a relative ridge of 1e-9: a current of fewer than order/2
        # sinusoids (or a constant one) leaves X rank-deficient, and then any solution
        # forecasts it; this one is the minimum-norm solution to within the ridge, at a
        # tenth of the cost of an SVD least squares (a refit is a p99 spike of the step)
        scale = np.trace(G, axis1=1, axis2=2) / (p + 1)
        G = G + (1e-9 * scale)[:, None, None] * np.eye(p + 1)
        coef = np.linalg.solve(G, b[..., None])[..., 0]  # (2, p + 1)
        comp = np.zeros((2, p + 1, p + 1))
        comp[:, 0] = coef
        comp[:, 1:p, : p - 1] = np.eye(p - 1)
        comp[:, p, p] = 1.0
        power = comp
        for h in range(self.N + 1):
            F[:, h] = power[:, 0]
            power = power @ comp
        return F

    def make_step(self, k: int, history: SampleHistory) -> np.ndarray | None:
        """(N+1, 2) forecasts of k+1..k+N+1 from the samples up to k, or None."""
        p = self.order
        if not history.has(k - self.n_fit - p + 1, k):
            return None
        if self._F is None or k - self._fitted_k >= self.refit:
            self._F = self._fit(k, history)
            self._fitted_k = k
        z = np.ones((p + 1, 2))
        z[:p] = history.span(k - p + 1, p)[::-1]
        return np.einsum("ahj,ja->ha", self._F, z)


class RealisedErrorBound:
    """Per candidate mean, the largest realised interval-0 errors |w_bar_0(true) - w_bar_0|
    over its last ``window`` errors in the current regime, per axis
    (:class:`~lrmpc_ros.control.window_max.WindowMax`)."""

    def __init__(self, n_candidates: int, window: int):
        self.window = window
        self._rings = [WindowMax(window, 2) for _ in range(n_candidates)]

    def restart(self) -> None:
        for ring in self._rings:
            ring.restart()

    def add(self, errors: np.ndarray, which) -> None:
        """errors (C, 2) of this step; which (C,) bool: the candidates that predicted."""
        for ring, row, predicted in zip(self._rings, errors.tolist(), which, strict=True):
            if predicted:
                ring.add(row)

    def count(self, c: int) -> int:
        return self._rings[c].count

    def established(self, min_errors: int) -> list[bool]:
        """Per candidate whether at least ``min_errors`` errors are in its window."""
        return [ring.count >= min_errors for ring in self._rings]

    def bound(self, c: int) -> np.ndarray:
        return self._rings[c].max


class MeanSelector:
    """Chooses the mean the MPC uses among candidate predictions (``CANDIDATES`` order,
    hold last) by their realised errors: per candidate the running mean square (memory
    ~20 steps; d and q, offsets 1..N+1) of the error of what it predicted h steps ago for
    the sample just measured, scored once it has predicted for N+1 steps in a row. A
    candidate other than hold is used only when its rms is at most ``min_skill`` times
    the hold's: a current that does not repeat (a constant one, a network transient) is
    held, since fed back late it can excite the network. Candidates whose W-hat_1 is
    established come first. Restarted at every load change."""

    def __init__(self, N: int, names: tuple[str, ...], min_skill: float):
        self.N = N
        self.names = names
        self.min_skill = min_skill
        m = N + 2  # ring of target instants: slot k mod m holds the predictions for k
        self._by_target = np.zeros((len(names), m, N + 1, 2))  # [c, slot, offset h-1]
        self._write = [
            ((k + np.arange(1, N + 2)) % m, np.arange(N + 1)) for k in range(m)
        ]  # per k mod m: the slots and offsets of the predictions made at k
        self._ms = [math.nan] * len(names)
        self._run = [0] * len(names)  # steps in a row with a prediction

    def restart(self) -> None:
        self._ms = [math.nan] * len(self.names)
        self._run = [0] * len(self.names)

    def make_step(
        self, k: int, i_o: np.ndarray, predictions: np.ndarray, available, established
    ) -> int:
        """predictions (C, N+1, 2): each candidate's s_1..s_{N+1} made now; available (C,):
        whether it predicted (the hold always does); established (C,): whether its W-hat_1
        is learned (preferred: a candidate that is not yet costs the worst-case set);
        returns the candidate to use."""
        N, m = self.N, self.N + 2
        err = self._by_target[:, k % m] - i_o  # what each predicted h steps ago for k
        ms_now = np.einsum("chq,chq->c", err, err).tolist()
        for c, avail in enumerate(available):
            run = self._run[c] + 1 if avail else 0
            self._run[c] = run
            if run <= N + 1:
                self._ms[c] = math.nan
            elif math.isnan(self._ms[c]):
                self._ms[c] = ms_now[c]
            else:
                self._ms[c] += 0.05 * (ms_now[c] - self._ms[c])
        slots, offsets = self._write[k % m]
        self._by_target[:, slots, offsets] = predictions
        hold = len(self.names) - 1
        ms_hold = self._ms[hold]
        if math.isnan(ms_hold):
            return hold
        limit = self.min_skill**2 * ms_hold
        # first among the candidates whose W-hat_1 is established, then among all
        for group in (established, None):
            best, best_ms = hold, limit
            for c in range(hold):
                if (group is None or group[c]) and self._ms[c] <= best_ms:  # nan: False
                    best, best_ms = c, self._ms[c]
            if best != hold:
                return best
        return hold


class PreviewStep(NamedTuple):
    """What the preview gives the tube MPC at step k (immutable; a named tuple: cheaper
    to build every step than a frozen dataclass)."""

    w_bar: np.ndarray  # (N, 2) [A]: per-interval ZOH-equivalent load current
    halfwidths: np.ndarray  # (2,) [A]: W-hat_1(k)
    mean: str  # the candidate used: periodic | gp | hold
    predicted: bool  # every offset predicted (False: hold, or some offsets held)
    w1_inside: float  # coverage of step k-2 (module docstring); nan from predict()
    change: bool  # a load change detected at k (the regime restarts)
    w_bar_true_km2: np.ndarray | None  # (2,) [A]: the realised w_bar_0 of step k-2, or None


class Preview:
    """lrmpc's preview: ``make_step(k, i_o, f_hz, estimate) -> PreviewStep``.

    A_c, E_c: the nominal filter of eq. (4) in the DG frame; cfg: the controller's
    ``mpc.lrmpc_*`` settings (and ``rmpc_w1_halfwidth_a``, the worst case).
    """

    def __init__(self, A_c, E_c, T_s: float, N: int, cfg):
        if cfg.lrmpc_preview not in PREVIEW_MEANS:
            raise ValueError(f"mpc.lrmpc_preview must be one of {PREVIEW_MEANS}")
        if cfg.lrmpc_w1 not in W1_MODES:
            raise ValueError(f"mpc.lrmpc_w1 must be one of {W1_MODES}")
        self.N = N
        self.cfg = cfg
        self.zoh = ZOHInterpolation(voltage_matching_map(A_c, E_c, T_s), N)
        self.predictor = PeriodicPredictor(
            N,
            T_s,
            int(cfg.lrmpc_ripple_order),
            cfg.lrmpc_change_sigma,
            cfg.lrmpc_change_floor_a,
            cfg.rmpc_w1_halfwidth_a,
        )
        self.bounds = RealisedErrorBound(len(CANDIDATES), int(cfg.lrmpc_w1_window))
        self._clip = (float(cfg.lrmpc_w1_floor_a), float(cfg.rmpc_w1_halfwidth_a))
        # ring of the last 3 steps: (k, w_bar_0 of every candidate, which predicted,
        # w_bar_0 used, W-hat_1 used)
        self._planned: list[tuple | None] = [None] * 3
        self._four = np.empty((len(CANDIDATES), 4, 2))  # s_{-1}, s_0, s_1, s_2 per candidate
        # w_bar_0 = [s_{-1}, s_0, s_1, s_2] (flattened) @ _interval_rows
        self._interval_rows = np.concatenate([h.T for h in self.zoh.H])
        self.ar = ARPredictor(N)
        # the AR only when chosen: under auto it destabilised four-dg-droop with the robust
        # K (its forecast of a network transient, fed back, excites the network) and gave
        # no THD on the single-DG scenarios (docs/preview.md)
        self._use_ar = cfg.lrmpc_preview == "ar"
        self.selector = MeanSelector(N, CANDIDATES, cfg.lrmpc_min_skill)
        self._candidates = np.empty((len(CANDIDATES), N + 1, 2))
        self._fixed = CANDIDATES.index(cfg.lrmpc_preview) if cfg.lrmpc_preview != "auto" else -1
        self.worst_case = np.full(2, float(cfg.rmpc_w1_halfwidth_a))
        self._unscored: tuple | None = None  # step k's data for finish_step

    def _gp_mean(self, out: np.ndarray, k: int, f_hz: float, i_o, estimate) -> bool:
        """out (N+1, 2) = the GP's mu*(k+1..k+N+1), True; or i_o(k) held, False: no valid
        estimate, too short, or a change within the last period (the estimate predates it)."""
        N = self.N
        regime_age = k - self.predictor.history.k_regime
        if (
            estimate is None
            or not estimate.valid
            or estimate.mean.shape[0] < N + 2
            or regime_age < self.predictor.lag(f_hz) + 3
        ):
            out[:] = i_o
            return False
        out[:] = estimate.mean[1 : N + 2]
        return True

    def _established(self) -> list[bool]:
        """Per candidate whether its W-hat_1 is learned (always, with the GP's band)."""
        if self.cfg.lrmpc_w1 == "gp":
            return [True] * len(CANDIDATES)
        return self.bounds.established(self.cfg.lrmpc_w1_min_errors)

    def _halfwidths(self, used: int, predicted: bool, estimate) -> np.ndarray:
        c = self.cfg
        if c.lrmpc_w1 == "gp":
            if not predicted or estimate is None or not estimate.valid:
                return self.worst_case
            radius = np.max(estimate.radius[1 : self.N + 2], axis=0)
            hw = radius + (estimate.dmu_revision if c.lrmpc_use_revision_dmu else estimate.dmu)
        elif self.bounds.count(used) < c.lrmpc_w1_min_errors:
            return self.worst_case
        else:
            hw = self.bounds.bound(used)
        # never larger than the worst-case W_1 of rmpc (a learned subset of the same
        # design envelope), nor smaller than the floor
        lo, hi = self._clip
        return np.array([min(max(v, lo), hi) for v in hw.tolist()])

    def make_step(self, k: int, i_o: np.ndarray, f_hz: float, estimate=None) -> PreviewStep:
        """:meth:`predict`, then :meth:`finish_step` (its ``w1_inside`` filled in)."""
        step = self.predict(k, i_o, f_hz, estimate)
        return step._replace(w1_inside=self.finish_step())

    def predict(self, k: int, i_o: np.ndarray, f_hz: float, estimate=None) -> PreviewStep:
        """What the MPC needs at step k (its ``w1_inside`` is nan: :meth:`finish_step`
        scores, after the command, what only later steps use)."""
        if self._unscored is not None:
            self.finish_step()
        s, periodic_held, change = self.predictor.make_step(k, i_o, f_hz)
        if change:
            self.bounds.restart()
            self.selector.restart()
            self.ar.restart()
        candidates = self._candidates
        ar = self.ar.make_step(k, self.predictor.history) if self._use_ar else None
        candidates[0] = i_o if ar is None else ar
        candidates[1] = s[2:]
        gp_valid = self._gp_mean(candidates[2], k, f_hz, i_o, estimate)
        candidates[3] = i_o
        mode = self.cfg.lrmpc_preview
        available = (ar is not None, not periodic_held, gp_valid, True)
        used = (
            self.selector.make_step(k, i_o, candidates, available, self._established())
            if mode == "auto"
            else self._fixed
        )
        s[2:] = candidates[used]
        predicted = (
            (used == 0 and ar is not None)
            or (used == 1 and not periodic_held)
            or (used == 2 and gp_valid)
        )
        w_bar = self.zoh(s)
        hw = self._halfwidths(used, predicted, estimate)
        realised = self._realised_km2(k)
        self._unscored = (k, s, available, w_bar[0], hw, realised)
        return PreviewStep(w_bar, hw, CANDIDATES[used], predicted, math.nan, change, realised)

    def _realised_km2(self, k: int) -> np.ndarray | None:
        """The realised w_bar_0 of step k-2 (its cubic needs the samples k-3..k), or None
        while step k-2 has no plan to score."""
        planned = self._planned[(k - 2) % 3]
        history = self.predictor.history
        if planned is None or planned[0] != k - 2 or not history.has(k - 3, k):
            return None
        return self._interval_rows.T @ history.span(k - 3, 4).reshape(-1)

    def finish_step(self) -> float:
        """After the command of the last :meth:`predict` (step k): remember step k's
        interval-0 plans and score step k-2's, now complete in the samples: each
        predicting candidate's error enters its bound (used from step k+1 on). Returns
        ``w1_inside``: whether the error of the mean used at k-2 lay inside the W-hat_1
        used (nan before a step is scored, and when nothing is pending)."""
        if self._unscored is None:
            return math.nan
        k, s, available, w_bar_0, hw, realised = self._unscored
        self._unscored = None
        candidates = self._candidates  # not yet overwritten: the next predict comes later
        four = self._four
        four[:, :2] = s[:2]
        four[:, 2:] = candidates[:, :2]
        w0_all = four.reshape(len(four), -1) @ self._interval_rows
        planned = self._planned[(k - 2) % 3]
        self._planned[k % 3] = (k, w0_all, available, w_bar_0, hw)
        if realised is None:
            return math.nan
        _, w0_all, was_available, w0_used, hw_used = planned
        self.bounds.add(np.abs(realised - w0_all), was_available)
        inside = all(
            abs(a - b) <= h
            for a, b, h in zip(realised.tolist(), w0_used.tolist(), hw_used.tolist(), strict=True)
        )
        return float(inside)
