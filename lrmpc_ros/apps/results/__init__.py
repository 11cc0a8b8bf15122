"""What one run produced, in one format for every mode: RunRecord (:mod:`record`),
summary.json (:mod:`summary`), report.md and figures (:mod:`writer`), written and printed
by :mod:`outputs`."""
