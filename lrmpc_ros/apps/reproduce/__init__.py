"""``lrmpc-reproduce``: the paper's results in one command (issue 11).

:mod:`jobs` (one closed-loop run, scenario variants), :mod:`plan` (the job list of every
section, without duplicates), :mod:`workers` (spawned worker processes, progress bar),
the sections :mod:`paper_tables`, :mod:`droop`, :mod:`robustness`, :mod:`rating`,
:mod:`departures`, the reference values :mod:`paper_values`, :mod:`ripple`,
:mod:`figures`, :mod:`report` (report.md, results.json) and :mod:`cli`.
"""
