"""The plant's lockstep barrier: the commands of every DG for step k (ROS-free).

In lockstep the plant advances from step k to k+1 only once every DG's command for step
k is in, so a run gives the same numbers however fast or loaded the machine is. A command
that is ``timeout_s`` late is not waited for any longer: the DG's previous applied
command is held and the step counted as missed for it, so the run never deadlocks.
Free-running, a wall timer advances the plant and the barrier only collects what has
arrived by then (never complete, never overdue).

:class:`LockstepBarrier` takes events, with the time passed in (it never reads a clock):
:meth:`~LockstepBarrier.open` when the measurements of step k are out,
:meth:`~LockstepBarrier.command` per arriving command (True: step k is complete, advance
now), :meth:`~LockstepBarrier.overdue` on a timer (the DGs to give up on), and
:meth:`~LockstepBarrier.take` to close step k with the commands to apply.

Per DG it counts ``missed`` steps (previous command held), ``late`` commands (for a step
already taken), ``duplicate`` commands (a second one for the open step: the first
stays) and ``future`` commands (for a step whose measurement is not out yet: no
controller can have computed it). A command before the run has started is ignored.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepCommands:
    """What the plant applies over [t_k, t_k+1), per DG."""

    k: int
    u: dict[str, np.ndarray]  # the DG's command of step k, or its held previous one [V]
    frequencies: dict[str, float]  # DGs whose command carried a finite frame frequency [Hz]
    missed: tuple[bool, ...]  # per DG (barrier order): no command came, the previous held


class LockstepBarrier:
    """Collects the commands of step k from every DG; see the module doc.

    ``timeout_s`` may be changed between events (a node parameter). ``k`` is the step
    whose commands are collected; ``waiting`` is True between :meth:`open` and
    :meth:`take`, ``opened_at`` the time given to :meth:`open`.
    """

    def __init__(self, dgs: Iterable[str], timeout_s: float, free_running: bool = False):
        self.dgs = tuple(dgs)
        if not self.dgs or len(set(self.dgs)) != len(self.dgs):
            raise ValueError(f"dgs must be distinct names, at least one, got {self.dgs}")
        if isinstance(timeout_s, bool) or not (
            isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s > 0
        ):
            raise ValueError(f"timeout_s must be a finite number > 0, got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.free_running = bool(free_running)
        self.k = 0
        self.waiting = False
        self.opened_at = 0.0
        self.missed = dict.fromkeys(self.dgs, 0)
        self.late = dict.fromkeys(self.dgs, 0)
        self.duplicate = dict.fromkeys(self.dgs, 0)
        self.future = dict.fromkeys(self.dgs, 0)
        self._u: dict[str, np.ndarray] = {}
        self._f: dict[str, float] = {}

    def open(self, now: float) -> None:
        """The measurements of step k are out (at ``now``): collect its commands."""
        self.waiting, self.opened_at = True, now

    def command(self, dg: str, step: int, u: np.ndarray, f_hz: float | None = None) -> bool:
        """``dg``'s command ``u`` for ``step`` (with droop, its frame frequency ``f_hz``).

        True if it completes step k in lockstep: every DG's command is in, advance now.
        """
        if dg not in self.missed:
            raise ValueError(f"dg must be one of {self.dgs}, got {dg!r}")
        if step < self.k:
            self.late[dg] += 1
            return False
        if step > self.k:
            self.future[dg] += 1
            return False
        if not self.waiting:
            return False
        if dg in self._u:
            self.duplicate[dg] += 1
            return False
        self._u[dg] = u
        if f_hz is not None and math.isfinite(f_hz):
            self._f[dg] = f_hz
        return not self.free_running and len(self._u) == len(self.dgs)

    def overdue(self, now: float) -> tuple[str, ...]:
        """Lockstep: the DGs whose command of step k is still missing ``timeout_s`` after
        it opened, to be held (empty while in time, when none is missing, or free-running)."""
        if self.free_running or not self.waiting or now - self.opened_at < self.timeout_s:
            return ()
        return tuple(dg for dg in self.dgs if dg not in self._u)

    def take(self, held: Mapping[str, np.ndarray]) -> StepCommands:
        """Close step k: the commands that came, ``held[dg]`` (the DG's previous applied
        command) for each that did not, counted as missed; then collect for step k+1."""
        u, missed = {}, []
        for dg in self.dgs:
            c = self._u.get(dg)
            missed.append(c is None)
            if c is None:
                self.missed[dg] += 1
                c = held[dg]
            u[dg] = c
        frequencies = {dg: self._f[dg] for dg in self.dgs if dg in self._f}
        out = StepCommands(self.k, u, frequencies, tuple(missed))
        self._u, self._f = {}, {}
        self.k += 1
        self.waiting = False
        return out
