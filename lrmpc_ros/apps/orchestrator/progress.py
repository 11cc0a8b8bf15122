"""A small progress line on stderr: simulated time reached and steps per second."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total_steps: int, T_s: float, enabled: bool = True, every_s: float = 0.5):
        self.total = max(int(total_steps), 1)
        self.T_s = T_s
        self.enabled = enabled and total_steps > 0
        self.every = every_s
        self.t0 = time.perf_counter()
        self._last = self.t0

    def update(self, k: int, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.every:
            return
        self._last = now
        el = max(now - self.t0, 1e-9)
        sys.stderr.write(
            f"\r  t_sim {k * self.T_s * 1e3:8.1f} ms / {self.total * self.T_s * 1e3:.1f} ms"
            f"  {100 * k / self.total:5.1f} %  {k / el:8.0f} steps/s"
        )
        sys.stderr.flush()

    def close(self, k: int) -> None:
        if self.enabled:
            self.update(k, force=True)
            sys.stderr.write("\n")
