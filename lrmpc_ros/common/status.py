"""Controller step statuses and their codes on the wire and in records (one definition).

A controller reports per step which input it applied; everything except ``optimal``
counts as a fallback in the summary. ``missed`` is recorded by the orchestrator for a
step whose command never reached the plant (lockstep timeout).
"""

from __future__ import annotations

OPTIMAL = "optimal"
CANDIDATE = "candidate"  # Theorem 1's shifted plan plus terminal law (eq. nextsol)
ANCILLARY = "ancillary"  # saturated u_r + K (x - x_r)
HOLD = "hold"  # last command held (bad input); PI's only non-optimal state is saturation
MISSED = "missed"  # no command for this step reached the plant

FALLBACK_STATUSES = frozenset({CANDIDATE, ANCILLARY, HOLD})

STATUS_CODES = {OPTIMAL: 0, CANDIDATE: 1, ANCILLARY: 2, HOLD: 3, MISSED: 4}
STATUS_NAMES = {v: k for k, v in STATUS_CODES.items()}


def status_code(status: str) -> int:
    """The code of ``status``; an unknown status is recorded as ``hold``."""
    return STATUS_CODES.get(status, STATUS_CODES[HOLD])


def is_fallback_code(code: float) -> bool:
    return STATUS_NAMES.get(int(code), HOLD) in FALLBACK_STATUSES
