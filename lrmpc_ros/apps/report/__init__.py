"""report.md and figures of a run (:mod:`writer`); lrmpc-report (:mod:`cli`) from a bag."""
