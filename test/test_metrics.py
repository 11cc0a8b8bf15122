"""Metrics: exact THD over whole cycles, rejection of other windows, rms error, violations."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lrmpc_ros.common import metrics

FS = 40_000.0
F0 = 60.0


def synth(n, amps, phases, dc=0.0, fs=FS, f0=F0):
    t = np.arange(n) / fs
    x = np.full(n, dc)
    for h, a in amps.items():
        x += a * np.cos(2 * np.pi * h * f0 * t + phases.get(h, 0.0))
    return x


def exact_thd(amps, max_order=50):
    a1 = amps[1]
    return 100.0 * math.sqrt(sum(a * a for h, a in amps.items() if 2 <= h <= max_order)) / a1


def test_thd_exact_on_synthetic_waveform():
    amps = {1: 489.9, 5: 12.3, 7: 7.1, 11: 3.3, 13: 1.7, 2: 0.4, 49: 0.05, 50: 0.02, 53: 9.0}
    phases = {1: 0.3, 5: -1.1, 7: 2.0, 11: 0.7, 13: -2.5, 2: 0.1, 49: 1.0, 50: -0.4, 53: 0.9}
    x = synth(4000, amps, phases, dc=3.0)  # 6 cycles
    got = metrics.thd(x, FS, F0, 50)
    assert abs(got - exact_thd(amps, 50)) < 1e-9  # the 53rd is beyond max_order: excluded
    amp = metrics.harmonic_spectrum(x, FS, F0, 50)
    assert abs(amp[0] - 3.0) < 1e-9
    for h in (1, 5, 7, 11, 13, 2, 49, 50):
        assert abs(amp[h] - amps[h]) < 1e-9
    assert abs(metrics.thd(x, FS, F0, 13) - exact_thd(amps, 13)) < 1e-9
    assert abs(metrics.thd_percent(x, 1 / FS, F0, 50) - exact_thd(amps, 50)) < 1e-9


@settings(max_examples=25, deadline=None)
@given(
    a=st.lists(st.floats(0.0, 50.0), min_size=4, max_size=4),
    ph=st.lists(st.floats(-math.pi, math.pi), min_size=5, max_size=5),
    blocks=st.integers(1, 4),
)
def test_thd_exact_property(a, ph, blocks):
    amps = {1: 400.0, 5: a[0], 7: a[1], 11: a[2], 23: a[3]}
    phases = dict(zip((1, 5, 7, 11, 23), ph, strict=True))
    x = synth(2000 * blocks, amps, phases)
    assert abs(metrics.thd(x, FS, F0, 50) - exact_thd(amps)) < 1e-9


def test_other_sampling_rates():
    # 4 kHz: 200/3 samples per cycle -> 3 cycles = 200 samples; 50 Hz at 10 kHz: 200 per cycle
    amps = {1: 1.0, 5: 0.2, 7: 0.1}
    x = synth(200, amps, {5: 0.5}, fs=4000.0)
    assert abs(metrics.thd(x, 4000.0, 60.0, 15) - exact_thd(amps)) < 1e-9
    x = synth(200, amps, {}, fs=10_000.0, f0=50.0)
    assert abs(metrics.thd(x, 10_000.0, 50.0, 50) - exact_thd(amps)) < 1e-9


@pytest.mark.parametrize("n", [667, 666, 1000, 1333, 2001, 3999])
def test_non_whole_cycle_windows_rejected(n):
    x = synth(n, {1: 1.0, 5: 0.1}, {})
    with pytest.raises(ValueError, match="whole number of cycles"):
        metrics.thd(x, FS, F0)


def test_nyquist_rejected():
    x = synth(200, {1: 1.0}, {}, fs=4000.0)
    with pytest.raises(ValueError, match="fs/2"):
        metrics.harmonic_spectrum(x, 4000.0, 60.0, 40)


def test_waveform_thd_per_phase_and_mean():
    h = 1 / FS
    n = 8000
    t = np.arange(n) * h
    w = 2 * np.pi * F0
    abc = np.stack(
        [
            100 * np.cos(w * t - 2 * np.pi * p / 3)
            + (p + 1) * 2.0 * np.cos(5 * (w * t - 2 * np.pi * p / 3))
            for p in range(3)
        ]
    )
    r = metrics.waveform_thd(abc, h, F0, (0.05, 0.2))  # 9 cycles, 6000 samples
    for p in range(3):
        assert abs(r.per_phase[p] - 2.0 * (p + 1)) < 1e-9
    assert abs(r.mean - 4.0) < 1e-9
    assert r.n_cycles == 9 and r.n_samples == 6000
    with pytest.raises(ValueError, match="whole number of cycles"):
        metrics.waveform_thd(abc, h, F0, (0.05, 0.1125))  # 3.75 cycles, 2500 samples
    assert metrics.waveform_thd(abc, h, F0, (0.05, 0.1)).n_cycles == 3  # 3 cycles: exact
    with pytest.raises(ValueError, match="sampling grid"):
        metrics.waveform_thd(abc, h, F0, (0.0500001, 0.1000001))
    with pytest.raises(ValueError, match="beyond"):
        metrics.waveform_thd(abc, h, F0, (0.0, 0.25))


def test_rms_tracking_error_and_violations():
    t = np.arange(10) * 1e-3
    y = np.column_stack([np.full(10, 491.0), np.where(np.arange(10) % 2, 1.0, -1.0)])
    r = metrics.rms_tracking_error(t, y, [490.0, 0.0], window=(0.002, 0.006))
    assert np.allclose(r, [1.0, 1.0])
    v = metrics.count_violations(
        np.array([[0.0, 5.0], [2.0, -6.0], [0.5, 0.0]]), lower=[-1, -5], upper=[1, 5]
    )
    assert v.per_channel.tolist() == [1, 1] and v.any_channel == 1
    assert np.allclose(v.max_excess, [1.0, 1.0])
    with pytest.raises(ValueError, match="no samples"):
        metrics.rms_tracking_error(t, y, [0, 0], window=(1.0, 2.0))


def test_passive_filter_thd_of_a_known_harmonic_current():
    """A fundamental voltage of 400 V and a 5th-harmonic current of 20 A: the bare
    filter's THD is |Z(300 Hz)| 20 A / 400 V, Z = (R + j w L) || 1 / (j w C) by hand."""
    from lrmpc_ros.common.metrics import passive_filter_thd

    R, L, C = 1.5e-3, 100e-6, 100e-6
    h, f0 = 1 / 40e3, 60.0
    t = np.arange(int(0.1 / h)) * h
    shift = np.array([0.0, -2 * np.pi / 3, 2 * np.pi / 3])[:, None]
    v = 400 * np.sin(2 * np.pi * f0 * t + shift)
    i = 50 * np.sin(2 * np.pi * f0 * t + shift) + 20 * np.sin(5 * (2 * np.pi * f0 * t + shift))
    w = 2 * np.pi * 5 * f0
    z_l, z_c = R + 1j * w * L, 1 / (1j * w * C)
    expected = 100 * abs(z_l * z_c / (z_l + z_c)) * 20 / 400
    r = passive_filter_thd(v, i, h, f0, (0.0, 0.1), (R, L, C))
    assert r.mean == pytest.approx(expected, rel=1e-9)
    assert r.per_phase == pytest.approx((expected,) * 3, rel=1e-9)
    with pytest.raises(ValueError, match="v_abc and i_o_abc"):
        passive_filter_thd(v[:2], i[:2], h, f0, (0.0, 0.1), (R, L, C))
