"""lrmpc's preview of the model error w_2 (``mpc.lrmpc_w2: periodic``; beyond the paper).

The learned W_2 of control/model_error.py bounds the realised model error

    w_2(j) = z(j+1) - A z(j) - B u(j) - E w_bar_true(j)

of the nominal model by its largest recent values. In steady state w_2 is no noise: it
is the mismatch of the filter (A, B, E nominal, the plant +10 / +20 / +10 %) acting on a
state and a load current that repeat with the frame's ripple (period P = 1 / (order f T_s)
samples, 11.57 at 6 f = 360 Hz). Measured on table2-5-11-13-thd44.62 with the shipped
lrmpc: the window maximum of |w_2| is 20 / 55 V (v_d / v_q) and 2.7 / 6.7 A (i_fd / i_fq),
that of w_2(j) minus its cubic interpolation one period back 0.65 / 1.0 V and 0.8 / 0.8 A.

So, as the load current's periodic mean (control/preview.py), the rows of w_2 that are
not exact (v_d, v_q, i_fd, i_fq) are predicted one period back, d_s = w_2(k + s - P) for
the stages s = 0..N-1 (one 4-tap filter over the stored errors: every stage has the same
fraction; the newest error known at step k is that of period k-2), and the nominal model
gets them as a known disturbance, z~(s+1) = A z~(s) + B u~(s) + E w_bar(s) + d_s. The
tube then needs a W_2 only for what the prediction leaves, the residual
w_2(k) - d_0(k): its bound is the largest residual of the last ``window`` periods of the
regime, with the confidence rule of the learned L2 (used once ``min_errors`` residuals are
in: confidence 1 - 1/(n+1)) and the same clip to [floor, cap] x the design L2. Every
prediction is scored whether it was used or not, so the rule starts counting at the
regime's start. A load change (the preview's change detection) restarts the regime: the
errors of periods that straddle it (their samples j-1..j+2) are not used.

The controller calls it only for a DG whose frame is its own: under droop, behind lines
and in parallel with other DGs, the previewed error excited the network (docs/preview.md
section 8).

``make_step(k, w2_km2, change, f_hz) -> (d (N, 4) or None, L2 (n,) or None)``; None: no
preview this step (not enough errors of the regime, or the residual bound not yet
established); the controller then uses the learned |w_2| bound as before.
"""

from __future__ import annotations

import math

from lrmpc_ros.control.model_error import LearnedL2
from lrmpc_ros.control.preview import SampleHistory

__all__ = ["ModelErrorPreview", "PREVIEWED_ROWS"]

#: the rows of w_2 that are previewed: v_d, v_q, i_fd, i_fq (the stored-input rows of the
#: delay-augmented state are exact)
PREVIEWED_ROWS = 4


class ModelErrorPreview:
    """See the module docstring. N: horizon; T_s [s]; order: the ripple's order in the
    frame (6); L2_design (n,): the design half-widths; window, min_errors, floor, cap: as
    the learned L2 (``mpc.lrmpc_w2_*``)."""

    def __init__(
        self,
        N: int,
        T_s: float,
        order: int,
        L2_design,
        window: int,
        min_errors: int,
        floor: float,
        cap: float,
        gain: float,
    ):
        if not 0.0 < gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {gain!r}")
        self.gain = float(gain)
        self.N, self.T_s, self.order = int(N), float(T_s), int(order)
        # the residuals' bound: the learned L2's rule on the previewed rows
        self._residuals = LearnedL2(L2_design, window, min_errors, floor, cap, PREVIEWED_ROWS)
        self.history = SampleHistory(128, PREVIEWED_ROWS)  # w_2 rows by period index
        self._planned: list[tuple | None] = [None] * 3  # (k, d_0 of step k)
        self._regime: int | None = None  # the first period of the regime the residuals are of
        #: the residual |w_2 - d_0| of the period scored last (None: none scored)
        self.last_residual: list[float] | None = None

    def lag(self, f_hz: float) -> float:
        return 1.0 / (self.order * f_hz * self.T_s)

    def make_step(self, k: int, w2_km2, change: bool, f_hz: float):
        """Store w_2 of period k-2 (``w2_km2``: the learned L2's last error, or None),
        score the prediction made for it, and predict d_0..d_{N-1} of step k."""
        hist = self.history
        self.last_residual = None
        if w2_km2 is not None:
            j = k - 2
            rows = w2_km2[:PREVIEWED_ROWS]
            hist.push(j, rows)
            if hist.k_regime != self._regime:  # a jump in the periods: a new regime
                self._residuals.restart()
            planned = self._planned[j % 3]
            if planned is not None and planned[0] == j and j >= hist.k_regime:
                residual = [abs(a - b) for a, b in zip(rows.tolist(), planned[1], strict=True)]
                self._residuals.add(residual)
                self.last_residual = residual
        if change:  # periods up to k have samples before the change
            hist.restart(k + 1)
            self._residuals.restart()
        self._regime = hist.k_regime
        N = self.N
        t0 = k - self.lag(f_hz)
        i0 = math.floor(t0)
        first = i0 - 1
        if not hist.has(first, first + N + 2):
            self._planned[k % 3] = None
            return None, None
        d = hist.cubic(first, N, t0 - i0)
        d *= self.gain
        self._planned[k % 3] = (k, d[0].tolist())
        L2 = self._residuals.value()
        return (None, None) if L2 is None else (d, L2)
