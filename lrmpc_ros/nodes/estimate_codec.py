"""The GP prediction as named channels: a fixed layout, encoded and decoded (ROS-free).

``/<dg>/gp_estimate`` carries one :class:`~lrmpc_ros.gp.GPPrediction` per step, the
estimate of w_1 = i_o that the controller of step k+1 builds W-hat from (eq.
(distsethat)). The channels, in order (h = 0..H-1 the offset k+1+h, a = 0 (d), 1 (q)):

====================================  ====================================================
``step``                              the step the estimate is FOR (k+1)
``k``                                 the GP's last sample index (NaN: no sample yet)
``mean[h,a]`` ``var[h,a]``            predictive mean mu* [A], variance sigma*^2 [A^2]
``radius[h,a]``                       confidence half-width [A]
``dmu[a]`` ``dmu_revision[a]``        Delta mu [A] and its per-offset variant [A]
``resid[a]`` ``innovation[a]``        one-step residual [A], innovation [-]
``valid`` ``stale`` ``fitted``        the flags (0 or 1)
``fit_failed`` ``bad_sample``
``fast_path``
``n_samples[a]`` ``fit_count``        valid samples in the window, fits adopted
``kernel[a]=<name>``                  the kernel of axis a (one of gp.KERNELS); value:
                                      the number of its hyperparameters, which follow
``hyperparameters[a].<name>``         each hyperparameter of axis a (kernel's, sigma_n)
====================================  ====================================================

H and the hyperparameter names are read from the message; every channel name is then
checked against the layout they imply, every integer and flag against its range, and
every value is finite: the means within the DG's current bound, variances, radii and
the Delta mu / residual channels non-negative and bounded by it (its square for the
variance; :class:`~lrmpc_ros.common.bounds.SignalBounds`). So a message either rebuilds
a GPPrediction equal to the sender's, value for value (float64 bit for bit, arrays
read-only), or raises ValueError naming the channel. Nothing named by a message is ever
imported.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lrmpc_ros.common.bounds import SignalBounds
from lrmpc_ros.common.codec import index_names
from lrmpc_ros.gp import KERNELS, GPHyperparameters, GPPrediction

AXES = 2
#: the (H, 2) arrays, then the (2,) arrays, then the flags, in channel order
HORIZON_ARRAYS = ("mean", "var", "radius")
AXIS_ARRAYS = ("dmu", "dmu_revision", "resid", "innovation")
FLAGS = ("valid", "stale", "fitted", "fit_failed", "bad_sample", "fast_path")
_PARAM_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class EstimateLayout:
    """What the channel names of one estimate depend on: H and the hyperparameter names."""

    horizon: int
    kernels: tuple[str, ...]  # per axis
    param_names: tuple[tuple[str, ...], ...]  # per axis

    @classmethod
    def of(cls, pred: GPPrediction) -> EstimateLayout:
        hyper = pred.hyperparameters
        return cls(
            pred.mean.shape[0], tuple(h.kernel for h in hyper), tuple(h.names for h in hyper)
        )

    def names(self) -> list[str]:
        H = self.horizon
        out = ["step", "k"]
        for key in HORIZON_ARRAYS:
            out += index_names(key, (H, AXES))
        for key in AXIS_ARRAYS:
            out += index_names(key, (AXES,))
        out += FLAGS
        out += index_names("n_samples", (AXES,))
        out.append("fit_count")
        for a in range(AXES):
            out.append(f"kernel[{a}]={self.kernels[a]}")
            out += [f"hyperparameters[{a}].{p}" for p in self.param_names[a]]
        return out


def _float64(a, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.shape != shape:
        got = (a.dtype, a.shape) if isinstance(a, np.ndarray) else type(a).__name__
        raise ValueError(f"prediction field '{name}' must be a float64 array {shape}, got {got}")
    return a


class EstimateEncoder:
    """GPPrediction -> (names, values) of the estimate message; names kept per layout."""

    def __init__(self) -> None:
        self._layout = EstimateLayout(0, (), ())
        self._names: list[str] = []
        self._hyper: tuple[GPHyperparameters, ...] | None = None

    def encode(self, step_for: int, pred: GPPrediction) -> tuple[list[str], np.ndarray]:
        if not isinstance(pred, GPPrediction):
            raise ValueError(f"pred must be a GPPrediction, got {type(pred).__name__}")
        if len(pred.hyperparameters) != AXES:
            raise ValueError(f"pred.hyperparameters must have {AXES} axes")
        if not isinstance(pred.mean, np.ndarray) or pred.mean.ndim != 2:
            raise ValueError("prediction field 'mean' must be an (H, 2) array")
        hyper, H = pred.hyperparameters, pred.mean.shape[0]
        if hyper is not self._hyper or H != self._layout.horizon:  # a refit, or the first
            layout = EstimateLayout.of(pred)
            if layout != self._layout:
                self._layout, self._names = layout, layout.names()
            self._hyper = hyper
        parts = [np.array([float(step_for), math.nan if pred.k is None else float(pred.k)])]
        parts += [_float64(getattr(pred, key), key, (H, AXES)).ravel() for key in HORIZON_ARRAYS]
        parts += [_float64(getattr(pred, key), key, (AXES,)) for key in AXIS_ARRAYS]
        if len(pred.n_samples) != AXES:
            raise ValueError(f"pred.n_samples must have {AXES} entries, got {pred.n_samples}")
        scalars = [float(getattr(pred, f)) for f in FLAGS]
        scalars += [float(n) for n in pred.n_samples] + [float(pred.fit_count)]
        for a, h in enumerate(pred.hyperparameters):
            if len(h.values) != len(h.names):
                raise ValueError(f"pred.hyperparameters[{a}]: {h.names} but {h.values}")
            scalars += [float(len(h.values)), *h.values]
        parts.append(np.array(scalars))
        return self._names, np.concatenate(parts)


def _mismatch(names: Sequence[str], expected: Sequence[str]) -> ValueError:
    for i, (got, want) in enumerate(zip(names, expected, strict=False)):
        if got != want:
            return ValueError(f"estimate channel {i} is '{got}', expected '{want}'")
    return ValueError(f"estimate has {len(names)} channels, its layout {len(expected)}")


def parse_layout(names: Sequence[str]) -> EstimateLayout:
    """The layout that ``names`` claim (H, kernels, hyperparameter names), checked whole."""
    horizon = sum(1 for n in names if n.startswith("mean[")) // AXES
    if horizon < 1:
        raise ValueError("estimate has no 'mean[h,a]' channels")
    kernels, params = [], []
    for a in range(AXES):
        tag = f"kernel[{a}]="
        at = [i for i, n in enumerate(names) if n.startswith(tag)]
        if len(at) != 1:
            raise ValueError(f"estimate needs one channel '{tag}<kernel>', found {len(at)}")
        kernel = names[at[0]][len(tag) :]
        if kernel not in KERNELS:
            raise ValueError(f"estimate channel '{names[at[0]]}': kernel not in {KERNELS}")
        prefix = f"hyperparameters[{a}]."
        p = tuple(n[len(prefix) :] for n in names[at[0] + 1 :] if n.startswith(prefix))
        bad = [q for q in p if not _PARAM_NAME.match(q)]
        if bad or len(set(p)) != len(p):
            raise ValueError(f"estimate hyperparameter names of axis {a} are bad: {list(p)}")
        kernels.append(kernel)
        params.append(p)
    layout = EstimateLayout(horizon, tuple(kernels), tuple(params))
    expected = layout.names()
    if list(names) != expected:
        raise _mismatch(names, expected)
    return layout


def value_limits(layout: EstimateLayout, i_abs: float) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the array channels of ``layout`` (mean .. innovation), in order:
    mean within +-i_abs, var in [0, i_abs^2], radius, dmu, dmu_revision, resid in
    [0, i_abs], innovation (dimensionless) in [0, inf)."""
    n = layout.horizon * AXES
    upper = {"mean": i_abs, "var": i_abs**2, "innovation": math.inf}
    lo, hi = [], []
    for key in HORIZON_ARRAYS:
        lo += [-i_abs if key == "mean" else 0.0] * n
        hi += [upper.get(key, i_abs)] * n
    for key in AXIS_ARRAYS:
        lo += [0.0] * AXES
        hi += [upper.get(key, i_abs)] * AXES
    return np.array(lo), np.array(hi)


def _check_block(block: np.ndarray, limits, layout: EstimateLayout) -> None:
    lo, hi = limits
    # the common case first: isfinite before the comparisons, so no NaN is ever compared
    if np.isfinite(block).all() and (block >= lo).all() and (block <= hi).all():
        return
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(block) & (block >= lo) & (block <= hi)
    i = int(np.flatnonzero(~ok)[0])
    raise ValueError(
        f"estimate channel '{layout.names()[2 + i]}' must be finite, in "
        f"[{lo[i]:.6g}, {hi[i]:.6g}], got {float(block[i])!r}"
    )


def _integer(x: float, channel: str) -> int:
    if not (math.isfinite(x) and x == int(x) and x >= 0):
        raise ValueError(f"estimate channel '{channel}' must be an integer >= 0, got {x!r}")
    return int(x)


def _flag(x: float, channel: str) -> bool:
    if x != 0.0 and x != 1.0:
        raise ValueError(f"estimate channel '{channel}' must be 0 or 1, got {x!r}")
    return x == 1.0


@dataclass(frozen=True)
class EstimateTail:
    """The scalar channels after the arrays (flags, counts, hyperparameters), parsed and
    checked: they change only at a refit, so a decoder parses them once per change."""

    flags: dict[str, bool]
    n_samples: tuple[int, int]
    fit_count: int
    hyperparameters: tuple[GPHyperparameters, ...]


def parse_tail(layout: EstimateLayout, rest: list[float]) -> EstimateTail:
    """The channels from ``valid`` on (``rest``) of a message of ``layout``, checked."""
    flags = {f: _flag(x, f) for f, x in zip(FLAGS, rest, strict=False)}
    o = len(FLAGS)
    n_samples = tuple(_integer(rest[o + a], f"n_samples[{a}]") for a in range(AXES))
    fit_count = _integer(rest[o + AXES], "fit_count")
    o += AXES + 1
    hyper = []
    for a in range(AXES):
        names = layout.param_names[a]
        if rest[o] != len(names):
            raise ValueError(
                f"estimate channel 'kernel[{a}]' counts {rest[o]!r} hyperparameters, "
                f"{len(names)} follow"
            )
        values = tuple(rest[o + 1 : o + 1 + len(names)])
        if not all(math.isfinite(x) for x in values):
            raise ValueError(f"estimate hyperparameters of axis {a} must be finite: {values}")
        hyper.append(GPHyperparameters(layout.kernels[a], names, values))
        o += 1 + len(names)
    return EstimateTail(flags, n_samples, fit_count, tuple(hyper))


@functools.lru_cache(maxsize=16)
def array_slices(layout: EstimateLayout) -> tuple[tuple[str, int, int, tuple[int, ...]], ...]:
    """(field, start, stop, shape) of each array field in the block after ``step``, ``k``."""
    H, out, o = layout.horizon, [], 0
    for key in HORIZON_ARRAYS:
        out.append((key, o, o + H * AXES, (H, AXES)))
        o += H * AXES
    for key in AXIS_ARRAYS:
        out.append((key, o, o + AXES, (AXES,)))
        o += AXES
    return tuple(out)


def unpack(
    layout: EstimateLayout,
    v: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    tail: EstimateTail | None = None,
) -> tuple[int, GPPrediction]:
    """(step, prediction) from the values of a message of ``layout`` (names checked), its
    array channels within ``limits`` (:func:`value_limits`); ``tail``: its scalar channels
    already parsed (None: parsed here)."""
    slices = array_slices(layout)
    n_arrays = slices[-1][2]
    block = np.array(v[2 : 2 + n_arrays], dtype=np.float64)  # a copy: the buffer is reused
    _check_block(block, limits, layout)
    block.flags.writeable = False  # and so are the views of it below
    arrays = {key: block[lo:hi].reshape(shape) for key, lo, hi, shape in slices}
    step_for, k = v[:2].tolist()
    if tail is None:
        tail = parse_tail(layout, v[2 + n_arrays :].tolist())
    pred = GPPrediction(
        k=None if math.isnan(k) else _integer(k, "k"),
        **arrays,
        **tail.flags,
        n_samples=tail.n_samples,
        fit_count=tail.fit_count,
        hyperparameters=tail.hyperparameters,
    )
    return _integer(step_for, "step"), pred


class EstimateDecoder:
    """(names, values) of an estimate message -> (step, GPPrediction); ValueError if bad.

    ``bounds``: the DG's signal bounds (None: only finiteness and signs are checked). The
    layout of the last message is kept: a message with the same names (every one
    compared) is unpacked at once, any other is parsed and checked whole first. So are
    its scalar channels (flags, counts, hyperparameters): parsed again only when their
    bytes differ from the last message's.
    """

    def __init__(self, bounds: SignalBounds | None = None) -> None:
        self._i_abs = bounds.i_abs if bounds is not None else math.inf
        self._names: list[str] = []
        self._layout: EstimateLayout | None = None
        self._limits = (np.zeros(0), np.zeros(0))
        self._tail_at = 0
        self._tail_bytes = b""
        self._tail: EstimateTail | None = None

    def decode(self, names: Sequence[str], values) -> tuple[int, GPPrediction]:
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (len(names),):
            raise ValueError(f"estimate has {len(names)} channel names and {v.shape} values")
        if self._layout is None or names != self._names:
            layout = parse_layout(names)
            self._layout, self._names = layout, list(names)
            self._limits = value_limits(layout, self._i_abs)
            self._tail_at, self._tail_bytes, self._tail = 2 + array_slices(layout)[-1][2], b"", None
        raw = v[self._tail_at :].tobytes()
        if raw != self._tail_bytes:
            self._tail = parse_tail(self._layout, v[self._tail_at :].tolist())
            self._tail_bytes = raw
        return unpack(self._layout, v, self._limits, self._tail)
