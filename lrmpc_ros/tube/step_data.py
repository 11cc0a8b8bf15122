"""The data of one step, d = [x_t; r; vec(w_bar_0..w_bar_{N-1}); w1_halfwidths].

Everything that changes from step to step enters eq. (OptimFinal) through d (Algorithm 1
steps 2-3: the measured state, the reference, the learned mean mu* and the half-widths
of W-hat_1). Every QP formulation is an affine function of d (plus the terminal scaling
theta), so d is the interface between a step and the QP.
"""

from __future__ import annotations

import math

import numpy as np

from lrmpc_ros.tube.sets import as_array

__all__ = ["StepData"]

_ARGUMENT = {"x": "x_t", "r": "r", "W": "w_mean_seq", "h1": "w1_halfwidths"}


class StepData:
    """The preallocated vector d with its validation (``ValueError`` naming the argument).

    ``load`` (fast path, every step) writes into :attr:`d`; ``parse`` (slow, readable)
    returns validated copies; :attr:`W` (N, q) and :attr:`h1` (q,) are views into d.
    """

    def __init__(self, n: int, p: int, q: int, N: int, w1_design: np.ndarray):
        self.n, self.p, self.q, self.N = n, p, q, N
        self.slices = {
            "x": slice(0, n),
            "r": slice(n, n + p),
            "W": slice(n + p, n + p + N * q),
            "h1": slice(n + p + N * q, n + p + N * q + q),
        }
        self._w1_design = np.array(w1_design, dtype=float)
        self.d = np.zeros(n + p + N * q + q)
        self.d[self.slices["h1"]] = self._w1_design
        self.W = self.d[self.slices["W"]].reshape(N, q)
        self.h1 = self.d[self.slices["h1"]]
        self._x, self._r = self.d[self.slices["x"]], self.d[self.slices["r"]]

    @property
    def size(self) -> int:
        return self.d.shape[0]

    def split(self, d):
        """(x, r, W, h1) views of a data vector d."""
        s = self.slices
        return d[s["x"]], d[s["r"]], d[s["W"]].reshape(self.N, self.q), d[s["h1"]]

    def load(self, x_t, r, w_mean_seq=None, w1_halfwidths=None) -> np.ndarray:
        """Write the step's data into d; returns x_t as a float array.

        w_mean_seq None: zero mean; a (q,) vector is held over the horizon.
        w1_halfwidths None: the design half-widths.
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
        # element by element in Python: cheaper than a numpy reduction at this size, and
        # without floating-point warnings (inf - inf)
        if not all(map(math.isfinite, self.d.tolist())):
            for name, arg in _ARGUMENT.items():
                if not np.isfinite(self.d[self.slices[name]]).all():
                    raise ValueError(f"{arg} must be finite")
        return x

    def parse(self, x_t, r, w_mean_seq=None, w1_halfwidths=None):
        """Validated copies (x, r, W (N, q), h1) of the step's data; d is not touched."""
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
        return x, r, W, h1
