"""Evaluation metrics: voltage THD, harmonic spectra, rms tracking error, constraint violations.

THD is computed by the DFT of a uniformly sampled waveform over a window that holds a whole
number M of fundamental cycles *and* a whole number N of samples; then harmonic h falls
exactly on DFT bin h M and the result is exact (no leakage, no windowing). At f_0 = 60 Hz
and 40 kHz one cycle is 666.67 samples, so windows must be multiples of 3 cycles (2000
samples, 50 ms). Any other window is rejected with ValueError rather than computed wrongly.

    THD = sqrt(sum_{h=2}^{max_order} A_h^2) / A_1 * 100 %     (A_h: peak amplitudes)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lrmpc_ros.common.timegrid import cycles_per_exact_window

_TOL = 1e-6


def whole_cycles(n_samples: int, fs: float, f_0: float) -> int:
    """Number of fundamental cycles in n_samples at fs; ValueError if not a whole number."""
    if n_samples <= 0:
        raise ValueError(f"empty window ({n_samples} samples)")
    cycles = n_samples * f_0 / fs
    m = int(round(cycles))
    if m < 1 or abs(cycles - m) > _TOL:
        m0 = cycles_per_exact_window(f_0, fs)
        raise ValueError(
            f"window of {n_samples} samples at fs = {fs:g} Hz is {cycles:.6f} cycles of "
            f"{f_0:g} Hz; THD needs a whole number of cycles with an integer sample count "
            f"(multiples of {m0} cycle(s) = {m0 * fs / f_0:g} samples here)"
        )
    return m


def harmonic_spectrum(x, fs: float, f_0: float, max_order: int = 50) -> np.ndarray:
    """Peak amplitudes A_h, h = 0..max_order (A_0 = |mean|) of x over its whole length.

    x: (n,) or (c, n) (then one spectrum per row). The length must be a whole number of
    cycles (whole_cycles); max_order f_0 must lie below the Nyquist frequency.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    m = whole_cycles(n, fs, f_0)
    if max_order < 1:
        raise ValueError(f"max_order must be >= 1, got {max_order}")
    if 2 * max_order * m >= n:
        raise ValueError(
            f"harmonic {max_order} ({max_order * f_0:g} Hz) is not below fs/2 = {fs / 2:g} Hz"
        )
    X = np.fft.rfft(x, axis=-1)
    idx = np.arange(max_order + 1) * m
    amp = 2.0 * np.abs(X[..., idx]) / n
    amp[..., 0] /= 2.0
    return amp


def thd_from_spectrum(amp) -> np.ndarray:
    """THD [%] from peak amplitudes (..., max_order + 1): harmonics 2..max_order over A_1."""
    amp = np.asarray(amp, dtype=float)
    return 100.0 * np.sqrt(np.sum(amp[..., 2:] ** 2, axis=-1)) / amp[..., 1]


def thd(x, fs: float, f_0: float, max_order: int = 50):
    """THD [%] of x (n,) or per row of (c, n), harmonics 2..max_order."""
    return thd_from_spectrum(harmonic_spectrum(x, fs, f_0, max_order))


def thd_percent(x, dt: float, f_0: float, max_order: int = 50) -> float:
    """THD [%] of one waveform x sampled every dt seconds (whole cycles, see thd)."""
    return float(thd(np.asarray(x, dtype=float).reshape(-1), 1.0 / dt, f_0, max_order))


@dataclass(frozen=True)
class THDResult:
    """Per-phase THD [%] (a, b, c), their mean, and the spectra (3, max_order + 1)."""

    per_phase: tuple[float, float, float]
    mean: float
    window: tuple[float, float]
    n_cycles: int
    n_samples: int
    spectrum: np.ndarray

    def as_dict(self) -> dict:
        return {
            "thd_a": self.per_phase[0],
            "thd_b": self.per_phase[1],
            "thd_c": self.per_phase[2],
            "thd_mean": self.mean,
            "window": list(self.window),
            "n_cycles": self.n_cycles,
        }


def _thd_result(amp, window, n_samples: int, h: float, f_0: float) -> THDResult:
    """THDResult of peak amplitudes amp (3, max_order + 1) over window (n_samples at h)."""
    per = thd_from_spectrum(amp)
    return THDResult(
        per_phase=tuple(float(v) for v in per),
        mean=float(np.mean(per)),
        window=(float(window[0]), float(window[1])),
        n_cycles=whole_cycles(n_samples, 1.0 / h, f_0),
        n_samples=n_samples,
        spectrum=amp,
    )


def window_indices(t0: float, t1: float, h: float, n_available: int) -> tuple[int, int]:
    """Sample indices [i0, i1) of the window [t0, t1) on a grid j h; both ends on the grid."""
    i0, i1 = t0 / h, t1 / h
    for name, v, t in (("t0", i0, t0), ("t1", i1, t1)):
        if abs(v - round(v)) > _TOL:
            raise ValueError(f"window {name} = {t} s is not on the sampling grid (step {h} s)")
    i0, i1 = int(round(i0)), int(round(i1))
    if not 0 <= i0 < i1:
        raise ValueError(f"window needs 0 <= t0 < t1, got [{t0}, {t1}]")
    if i1 > n_available:
        raise ValueError(
            f"window end {t1} s is beyond the simulated samples ({n_available * h:g} s)"
        )
    return i0, i1


def waveform_thd(abc, h: float, f_0: float, window, max_order: int = 50) -> THDResult:
    """THD of a three-phase waveform abc (3, n) sampled at j h over window [t0, t1)."""
    abc = np.asarray(abc, dtype=float)
    i0, i1 = window_indices(float(window[0]), float(window[1]), h, abc.shape[-1])
    seg = abc[:, i0:i1]
    amp = harmonic_spectrum(seg, 1.0 / h, f_0, max_order)
    return _thd_result(amp, window, i1 - i0, h, f_0)


def voltage_thd(log, dg: str = "dg1", window=None, max_order: int = 50, scenario=None) -> THDResult:
    """Voltage THD of a DG's terminal from a SimulationLog (window from the scenario if None)."""
    if window is None:
        if scenario is None:
            raise ValueError("give a window or the scenario")
        window = scenario.thd_window
        max_order = scenario.metrics.thd_max_order
    return waveform_thd(log.v_abc[dg], log.h_fine, log.f_0, window, max_order)


def current_thd(log, dg: str = "dg1", window=None, max_order: int = 50) -> THDResult:
    """THD of the load current i_o at a DG's terminal (window required)."""
    return waveform_thd(log.i_o_abc[dg], log.h_fine, log.f_0, window, max_order)


def lc_output_impedance(R_f: float, L_f: float, C_f: float, f_hz) -> np.ndarray:
    """Z(j w) = (R_f + j w L_f) / (1 - w^2 L_f C_f + j w R_f C_f): the terminal impedance
    of the LC filter fed by an ideal (stiff) voltage source, per phase."""
    w = 2.0 * np.pi * np.asarray(f_hz, dtype=float)
    return (R_f + 1j * w * L_f) / (1.0 - w**2 * L_f * C_f + 1j * w * R_f * C_f)


def passive_filter_thd(
    v_abc, i_o_abc, h: float, f_0: float, window, filt: tuple[float, float, float], max_order=50
) -> THDResult:
    """The voltage THD the bare LC filter would give with the same load current: an
    inverter producing a pure fundamental (the measured fundamental of ``v_abc``), so each
    harmonic h >= 2 of the terminal voltage is Z(h f_0) I_o,h (Z: :func:`lc_output_impedance`
    of ``filt`` = (R_f, L_f, C_f), I_o,h the load current's harmonic over ``window``). For
    a load that is a harmonic current source this is exact; a linear load in parallel
    would damp it slightly further."""
    v = np.asarray(v_abc, dtype=float)
    i = np.asarray(i_o_abc, dtype=float)
    if v.shape != i.shape or v.ndim != 2 or v.shape[0] != 3:
        raise ValueError(f"v_abc and i_o_abc must both be (3, n), got {v.shape}, {i.shape}")
    i0, i1 = window_indices(float(window[0]), float(window[1]), h, v.shape[-1])
    a_v = harmonic_spectrum(v[:, i0:i1], 1.0 / h, f_0, max_order)
    a_i = harmonic_spectrum(i[:, i0:i1], 1.0 / h, f_0, max_order)
    z = np.abs(lc_output_impedance(*filt, f_0 * np.arange(max_order + 1)))
    amp = a_i * z
    amp[:, 1] = a_v[:, 1]
    return _thd_result(amp, window, i1 - i0, h, f_0)


def rms_tracking_error(t, y, ref, window=None) -> np.ndarray:
    """Root-mean-square of y - ref per channel over samples with t in [t0, t1).

    t: (K,), y: (K, c), ref: (c,) or (K, c). Returns (c,) (e.g. [rms(v_d - v_d*),
    rms(v_q - v_q*)] for y = x[:, :2]).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    e = y - np.asarray(ref, dtype=float)
    if window is not None:
        m = (t >= window[0] - 1e-12) & (t < window[1] - 1e-12)
        if not m.any():
            raise ValueError(f"no samples in window {window}")
        e = e[m]
    return np.sqrt(np.mean(e**2, axis=0))


def tracking_error(log, dg: str, ref, window=None) -> tuple[float, float]:
    """rms (v_d, v_q) tracking error of a DG from a SimulationLog (true states)."""
    r = rms_tracking_error(log.t, log.x[dg][:, :2], ref, window)
    return float(r[0]), float(r[1])


@dataclass(frozen=True)
class Violations:
    """Samples outside [lower, upper] per channel (tolerance ``tol``) and in total."""

    per_channel: np.ndarray
    any_channel: int
    max_excess: np.ndarray


def count_violations(values, lower=None, upper=None, tol: float = 0.0) -> Violations:
    """Box-constraint violations of values (K, c) against lower/upper (c,) (None = unbounded)."""
    v = np.atleast_2d(np.asarray(values, dtype=float))
    c = v.shape[1]
    lo = np.full(c, -np.inf) if lower is None else np.broadcast_to(np.asarray(lower, float), (c,))
    hi = np.full(c, np.inf) if upper is None else np.broadcast_to(np.asarray(upper, float), (c,))
    excess = np.maximum(v - hi, lo - v)
    bad = excess > tol
    max_ex = np.where(bad.any(axis=0), np.max(np.where(bad, excess, -np.inf), axis=0), 0.0)
    return Violations(bad.sum(axis=0), int(bad.any(axis=1).sum()), max_ex)


def summary(sim) -> dict:
    """Scenario metrics of a finished run: THD (scenario window), rms errors, saturations."""
    sc = sim.scenario
    window = sc.thd_window
    out = {"scenario": sc.name, "thd_window": list(window), "dgs": {}}
    for g in sim.dg_names:
        r = voltage_thd(sim.log, g, window, sc.metrics.thd_max_order)
        ed, eq = tracking_error(sim.log, g, sim.reference[g], window)
        out["dgs"][g] = {
            **r.as_dict(),
            "rms_error_vd": ed,
            "rms_error_vq": eq,
            "saturations": int(sim.log.saturation_count[g]),
        }
    return out


def thd_at_frequency(x, dt: float, f: float, window, max_order: int = 50) -> float:
    """THD [%] of one waveform x (sampled every dt from t = 0) whose fundamental is f [Hz]
    (e.g. a droop frequency, not f_0): the largest whole number M of cycles of f ending at
    window[1] (and starting no earlier than window[0]), N = round(M / (f dt)) samples, and a
    DFT evaluated at exactly h f (h = 1..max_order). N differs from M / (f dt) by at most half
    a sample, so the leakage is O(0.5 / N) (4e-5 for 18 cycles at 40 kHz). At f = f_0 with an
    exact window it equals ``thd_percent``."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"f must be finite and > 0, got {f!r}")
    t0, t1 = float(window[0]), float(window[1])
    i1 = int(round(t1 / dt))
    if i1 > x.size:
        raise ValueError(f"window end {t1} s is beyond the samples ({x.size * dt:g} s)")
    M = int(np.floor((t1 - t0) * f + 1e-9))
    if M < 1:
        raise ValueError(f"window {window} holds no whole cycle of {f:g} Hz")
    N = int(round(M / (f * dt)))
    if 2 * max_order * f * dt >= 1.0:
        raise ValueError(f"harmonic {max_order} of {f:g} Hz is not below fs/2 = {0.5 / dt:g} Hz")
    seg = x[i1 - N : i1]
    n = np.arange(N)
    h = np.arange(1, max_order + 1)
    E = np.exp(-2j * np.pi * f * dt * np.outer(h, n))
    amp = 2.0 * np.abs(E @ seg) / N
    return float(100.0 * np.sqrt(np.sum(amp[1:] ** 2)) / amp[0])
