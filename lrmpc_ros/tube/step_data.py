"""The data of one step, d = [x_t; r; vec(w_bar_0..w_bar_{N-1}); w1_halfwidths; L2].

Everything that changes from step to step enters eq. (OptimFinal) through d (Algorithm 1
steps 2-3: the measured state, the reference, the learned mean mu* and the half-widths
of W-hat_1; beyond the paper, the half-widths L2 of the W_2 box, which lrmpc may learn
from the realised model error). Every QP formulation is an affine function of d (plus
the terminal scaling theta), so d is the interface between a step and the QP.
"""

from __future__ import annotations

import math

import numpy as np

from lrmpc_ros.tube.sets import as_array

__all__ = ["StepData"]

_ARGUMENT = {
    "x": "x_t",
    "r": "r",
    "W": "w_mean_seq",
    "h1": "w1_halfwidths",
    "h2": "w2_halfwidths",
}


class StepData:
    """The preallocated vector d with its validation (``ValueError`` naming the argument).

    ``load`` (fast path, every step) writes into :attr:`d`; ``parse`` (slow, readable)
    returns validated copies; :attr:`W` (N, q), :attr:`h1` (q,) and :attr:`h2` (n,) are
    views into d.
    """

    def __init__(self, n: int, p: int, q: int, N: int, hw_design: np.ndarray):
        self.n, self.p, self.q, self.N = n, p, q, N
        self.slices = {
            "x": slice(0, n),
            "r": slice(n, n + p),
            "W": slice(n + p, n + p + N * q),
            "h1": slice(n + p + N * q, n + p + N * q + q),
        }
        hw_design = np.array(hw_design, dtype=float)
        # hw = [W_1 half-widths (q); L2 (n, or none when W has no W_2 part)]
        if hw_design.ndim != 1 or hw_design.shape[0] not in (q, q + n):
            raise ValueError(f"hw_design must have {q} or {q + n} entries, got {hw_design.shape}")
        n2 = hw_design.shape[0] - q
        self.slices["h2"] = slice(n + p + N * q + q, n + p + N * q + q + n2)
        self._w1_design, self._w2_design = hw_design[:q].copy(), hw_design[q:].copy()
        self._w2_zero = self._w2_design == 0.0
        self.d = np.zeros(n + p + N * q + q + n2)
        self.d[self.slices["h1"]] = self._w1_design
        self.d[self.slices["h2"]] = self._w2_design
        self.W = self.d[self.slices["W"]].reshape(N, q)
        self.h1 = self.d[self.slices["h1"]]
        self.h2 = self.d[self.slices["h2"]]
        #: hw = [h1; h2] (adjacent in d): the half-widths of W as one view
        self.hw = self.d[self.slices["h1"].start : self.slices["h2"].stop]
        self._w2_zero_rows = np.flatnonzero(self._w2_zero).tolist()
        self._x, self._r = self.d[self.slices["x"]], self.d[self.slices["r"]]

    @property
    def size(self) -> int:
        return self.d.shape[0]

    def split(self, d):
        """(x, r, W, h1, h2) views of a data vector d."""
        s = self.slices
        return d[s["x"]], d[s["r"]], d[s["W"]].reshape(self.N, self.q), d[s["h1"]], d[s["h2"]]

    def load(self, x_t, r, w_mean_seq=None, w1_halfwidths=None, w2_halfwidths=None):
        """Write the step's data into d; returns x_t as a float array.

        w_mean_seq None: zero mean; a (q,) vector is held over the horizon.
        w1_halfwidths, w2_halfwidths None: the design half-widths (W_1 and L2).
        """
        x = np.asarray(x_t, dtype=float)
        if x.shape != self._x.shape:
            raise ValueError(f"x_t must have shape ({self.n},), got {x.shape}")
        self._x[:] = x
        r = np.asarray(r, dtype=float)
        if r.shape != self._r.shape:
            raise ValueError(f"r must have shape ({self.p},), got {r.shape}")
        self._r[:] = r
        if w_mean_seq is None:
            self.W[:] = 0.0
        else:
            W = np.asarray(w_mean_seq, dtype=float)
            if W.shape != self.W.shape and W.shape != self.h1.shape:
                raise ValueError(
                    f"w_mean_seq must have shape ({self.N}, {self.q}) or ({self.q},), got {W.shape}"
                )
            self.W[:] = W
        if w1_halfwidths is None:
            self.h1[:] = self._w1_design
        else:
            h = np.asarray(w1_halfwidths, dtype=float)
            if h.shape != self.h1.shape:
                raise ValueError(f"w1_halfwidths must have shape ({self.q},), got {h.shape}")
            if self.q and not min(h.tolist()) >= 0.0:  # NaN: here or below
                raise ValueError("w1_halfwidths must be >= 0 and not NaN")
            self.h1[:] = h
        self._load_h2(w2_halfwidths)
        # element by element in Python: cheaper than a numpy reduction at this size, and
        # without floating-point warnings (inf - inf)
        if not all(map(math.isfinite, self.d.tolist())):
            for name, arg in _ARGUMENT.items():
                if not np.isfinite(self.d[self.slices[name]]).all():
                    raise ValueError(f"{arg} must be finite")
        return x

    def _load_h2(self, w2_halfwidths) -> None:
        if w2_halfwidths is None:
            self.h2[:] = self._w2_design
            return
        h = np.asarray(w2_halfwidths, dtype=float)
        if h.shape != self.h2.shape:
            raise ValueError(f"w2_halfwidths must have shape {self.h2.shape}, got {h.shape}")
        values = h.tolist()
        if values and not min(values) >= 0.0:  # NaN: here or below
            raise ValueError("w2_halfwidths must be >= 0 and not NaN")
        if any(values[i] != 0.0 for i in self._w2_zero_rows):  # no generator there (design.py)
            raise ValueError("w2_halfwidths must be 0 where the design L2 is 0")
        self.h2[:] = h

    def parse(self, x_t, r, w_mean_seq=None, w1_halfwidths=None, w2_halfwidths=None):
        """Validated copies (x, r, W (N, q), h1, h2) of the step's data; d is not touched."""
        n, p, q, N = self.n, self.p, self.q, self.N
        x = as_array(x_t, "x_t", (n,))
        r = as_array(r, "r", (p,))
        if w_mean_seq is None:
            W = np.zeros((N, q))
        else:
            W = as_array(w_mean_seq, "w_mean_seq", None)
            if W.shape == (q,):
                W = np.tile(W, (N, 1))
            elif W.shape != (N, q):
                raise ValueError(f"w_mean_seq must have shape ({N}, {q}) or ({q},), got {W.shape}")
        if w1_halfwidths is None:
            h1 = self._w1_design.copy()
        else:
            h1 = as_array(w1_halfwidths, "w1_halfwidths", (q,))
            if (h1 < 0).any():
                raise ValueError("w1_halfwidths must be >= 0")
        if w2_halfwidths is None:
            h2 = self._w2_design.copy()
        else:
            h2 = as_array(w2_halfwidths, "w2_halfwidths", self._w2_design.shape)
            if (h2 < 0).any():
                raise ValueError("w2_halfwidths must be >= 0")
            if h2[self._w2_zero].any():
                raise ValueError("w2_halfwidths must be 0 where the design L2 is 0")
        return x, r, W, h1, h2
