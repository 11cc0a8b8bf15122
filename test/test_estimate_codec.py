"""The GP estimate's channel layout (lrmpc_ros.nodes.estimate_codec), without ROS: the
sender's GPPrediction comes back value for value, and a message that does not match
the layout is refused naming the channel."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lrmpc_ros.gp import GPConfig, GPHyperparameters, GPLoadEstimator, GPPrediction
from lrmpc_ros.nodes.estimate_codec import (
    AXIS_ARRAYS,
    FLAGS,
    HORIZON_ARRAYS,
    EstimateDecoder,
    EstimateEncoder,
)


def assert_same_prediction(a: GPPrediction, b: GPPrediction) -> None:
    """Field by field: the same Python types, arrays float64 of the same shape and bytes
    (NaN payloads included) and read-only."""
    assert type(b) is GPPrediction
    for f in dataclasses.fields(GPPrediction):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and y.dtype == x.dtype == np.float64, f.name
            assert y.shape == x.shape and y.tobytes() == x.tobytes(), f.name
            assert not y.flags.writeable, f.name
        elif f.name == "hyperparameters":
            assert len(x) == len(y) == 2
            for hx, hy in zip(x, y, strict=True):
                assert type(hy) is GPHyperparameters
                assert (hy.kernel, hy.names) == (hx.kernel, hx.names)
                assert all(type(v) is float for v in hy.values)
                assert np.array(hy.values).tobytes() == np.array(hx.values).tobytes()
        else:
            assert type(y) is type(x) and y == x, (f.name, x, y)
            if isinstance(x, tuple):
                assert all(type(e) is type(g) for e, g in zip(x, y, strict=True)), f.name


def _predictions(cfg: GPConfig, n: int, seed: int = 1):
    est = GPLoadEstimator(cfg)
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 250e-6
    try:
        for k in range(n):
            i_o = np.array([300.0, -20.0]) + 8.0 * np.sin(2 * np.pi * 360 * t[k])
            yield k, est.make_step(k, i_o + rng.normal(0.0, 0.1, 2))
    finally:
        est.close()


@pytest.mark.parametrize(
    "cfg",
    [
        GPConfig(refit_mode="sync", refit_interval=60, refit_latency=5),
        GPConfig(kernel="harmonic", horizon=3, refit_mode="sync", refit_interval=0),
    ],
    ids=["se-refits", "harmonic-H3"],
)
def test_round_trip_rebuilds_the_prediction_value_for_value(cfg):
    enc, dec = EstimateEncoder(), EstimateDecoder()
    fits = set()
    for k, pred in _predictions(cfg, 160):
        names, values = enc.encode(k + 1, pred)
        # what a subscriber holds: its own name list and a float64 buffer
        step, back = dec.decode(list(names), np.frombuffer(values.tobytes()))
        assert step == k + 1
        assert_same_prediction(pred, back)
        fits.add(pred.fit_count)
    if cfg.refit_interval:
        assert len(fits) > 1  # the hyperparameters changed on the way, and travelled


def test_no_sample_yet_travels_as_nan_and_comes_back_as_none():
    pred = next(p for _, p in _predictions(GPConfig(refit_interval=0), 1))
    pred = dataclasses.replace(pred, k=None)
    names, values = EstimateEncoder().encode(0, pred)
    assert math.isnan(values[names.index("k")])
    step, back = EstimateDecoder().decode(names, values)
    assert step == 0 and back.k is None
    assert_same_prediction(pred, back)


def test_layout_covers_every_field_of_the_prediction():
    covered = {"k", *HORIZON_ARRAYS, *AXIS_ARRAYS, *FLAGS}
    covered |= {"n_samples", "fit_count", "hyperparameters"}
    assert covered == {f.name for f in dataclasses.fields(GPPrediction)}


def _small_prediction() -> GPPrediction:
    mean = np.array([[1.5, -2.5]])
    spread = np.array([[1.5, 2.5]])
    two = np.array([0.25, 0.125])
    for a in (mean, spread, two):
        a.flags.writeable = False
    hyper = GPHyperparameters("se", ("h", "lambda", "sigma_n"), (3.0, 7.0, 0.1))
    return GPPrediction(
        k=41,
        mean=mean,
        var=spread,
        radius=spread,
        dmu=two,
        dmu_revision=two,
        resid=two,
        innovation=two,
        valid=True,
        stale=False,
        fitted=True,
        fit_failed=False,
        bad_sample=False,
        fast_path=True,
        n_samples=(48, 47),
        fit_count=2,
        hyperparameters=(hyper, hyper),
    )


def test_the_channel_layout_written_out():
    names, values = EstimateEncoder().encode(42, _small_prediction())
    hyper = [
        "hyperparameters[{a}].h",
        "hyperparameters[{a}].lambda",
        "hyperparameters[{a}].sigma_n",
    ]
    expected = ["step", "k", "mean[0,0]", "mean[0,1]", "var[0,0]", "var[0,1]"]
    expected += ["radius[0,0]", "radius[0,1]", "dmu[0]", "dmu[1]"]
    expected += ["dmu_revision[0]", "dmu_revision[1]", "resid[0]", "resid[1]"]
    expected += ["innovation[0]", "innovation[1]"]
    expected += ["valid", "stale", "fitted", "fit_failed", "bad_sample", "fast_path"]
    expected += ["n_samples[0]", "n_samples[1]", "fit_count"]
    expected += ["kernel[0]=se", *(h.format(a=0) for h in hyper)]
    expected += ["kernel[1]=se", *(h.format(a=1) for h in hyper)]
    assert names == expected
    assert values.tolist() == (
        [42.0, 41.0, 1.5, -2.5, 1.5, 2.5, 1.5, 2.5]
        + [0.25, 0.125] * 4
        + [1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 48.0, 47.0, 2.0]
        + [3.0, 3.0, 7.0, 0.1] * 2
    )


def _message():
    names, values = EstimateEncoder().encode(42, _small_prediction())
    return list(names), values.copy()


def _renamed(i: int, name: str):
    names, values = _message()
    names[i] = name
    return names, values


def _revalued(channel: str, value: float):
    names, values = _message()
    values[names.index(channel)] = value
    return names, values


@pytest.mark.parametrize(
    "message, error",
    [
        (_renamed(4, "hyperparameters.0.__class__=os.PathLike"), "channel 4 is"),
        (_renamed(16, "flag"), r"channel 16 is 'flag', expected 'valid'"),
        (_renamed(25, "kernel[0]=os.system"), "kernel not in"),
        (_renamed(26, "hyperparameters[0].a b"), "hyperparameter names of axis 0"),
        (_renamed(30, "kernel[0]=se"), r"one channel 'kernel\[0\]="),
        (_revalued("step", 41.5), "'step' must be an integer"),
        (_revalued("k", -1.0), "'k' must be an integer >= 0"),
        (_revalued("valid", 0.5), "'valid' must be 0 or 1"),
        (_revalued("n_samples[1]", math.inf), r"'n_samples\[1\]' must be an integer"),
        (_revalued("kernel[1]=se", 2.0), r"'kernel\[1\]' counts 2.0 hyperparameters, 3 follow"),
        ((["step"], np.zeros(1)), "no 'mean"),
        ((_message()[0], np.zeros(3)), "channel names and"),
        (_revalued("mean[0,1]", math.nan), r"'mean\[0,1\]' must be finite, in \[-inf, inf\]"),
        (_revalued("mean[0,0]", math.inf), r"'mean\[0,0\]' must be finite"),
        (_revalued("var[0,1]", -0.5), r"'var\[0,1\]' must be finite, in \[0, inf\]"),
        (_revalued("radius[0,0]", math.nan), r"'radius\[0,0\]' must be finite"),
        (_revalued("dmu[1]", -math.inf), r"'dmu\[1\]' must be finite"),
        (_revalued("innovation[0]", math.nan), r"'innovation\[0\]' must be finite"),
        (_revalued("hyperparameters[1].lambda", math.inf), "hyperparameters of axis 1 must"),
    ],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_decoder_refuses_a_message_off_the_layout(message, error):
    dec = EstimateDecoder()
    dec.decode(*_message())  # a good message first: the kept layout must not let these by
    with pytest.raises(ValueError, match=error):
        dec.decode(*message)


def test_decoder_bounds_the_currents_by_the_dgs_ratings():
    """With the DG's bounds, a mean or radius beyond SIGNAL_MARGIN i_peak (40.8 kA at
    Table I's 3 MVA, 600 V) and a variance beyond its square are refused; the same
    message within them is taken."""
    from lrmpc_ros.common.bounds import SignalBounds
    from lrmpc_ros.common.dg import DGParameters

    bounds = SignalBounds.of(DGParameters())
    i_abs = 10.0 * DGParameters().S_base / (1.5 * DGParameters().v_peak)
    assert bounds.i_abs == pytest.approx(i_abs, rel=1e-12) and 40_800 < i_abs < 40_900
    dec = EstimateDecoder(bounds)
    for channel, value, ok in [
        ("mean[0,0]", -0.999 * i_abs, True),
        ("mean[0,0]", -1.001 * i_abs, False),
        ("radius[0,1]", 1.001 * i_abs, False),
        ("var[0,0]", 0.999 * i_abs**2, True),
        ("var[0,0]", 1.001 * i_abs**2, False),
        ("dmu_revision[0]", 1e6, False),
    ]:
        message = _revalued(channel, value)
        if ok:
            assert dec.decode(*message)[0] == 42
        else:
            with pytest.raises(ValueError, match=channel.replace("[", r"\[").replace("]", r"\]")):
                dec.decode(*message)


def test_decoder_never_imports_what_a_message_names(monkeypatch):
    import builtins
    import importlib

    def refuse(*a, **kw):
        raise AssertionError("the decoder imported something")

    names, values = _message()
    dec = EstimateDecoder()
    monkeypatch.setattr(importlib, "import_module", refuse)
    monkeypatch.setattr(builtins, "__import__", refuse)
    step, back = dec.decode(names, values)
    with pytest.raises(ValueError):
        dec.decode(*_renamed(25, "kernel[0]=os"))
    monkeypatch.undo()
    assert step == 42 and back.fit_count == 2


@pytest.mark.parametrize(
    "change, error",
    [
        ({"mean": np.zeros((1, 2), dtype=np.float32)}, "'mean' must be a float64 array"),
        ({"dmu": np.zeros(3)}, "'dmu' must be a float64 array"),
        ({"mean": [[0.0, 0.0]]}, "'mean' must be an"),
        ({"n_samples": (1, 2, 3)}, "n_samples must have 2"),
        ({"hyperparameters": ()}, "hyperparameters must have 2"),
    ],
)
def test_encoder_refuses_a_prediction_it_cannot_write(change, error):
    pred = dataclasses.replace(_small_prediction(), **change)
    with pytest.raises(ValueError, match=error):
        EstimateEncoder().encode(1, pred)
    with pytest.raises(ValueError, match="must be a GPPrediction"):
        EstimateEncoder().encode(1, {"mean": 0})
