"""The paper's Tables II-IV: now one command, ``lrmpc-reproduce`` (this is a thin wrapper).

    .venv/bin/python benchmarks/paper_tables.py [--out DIR] [--jobs N] [--quick]

Writes DIR/report.md (every table with our value beside the paper's, the droop case, the
robustness and rating sweeps, the paper preset, the figures) and DIR/results.json;
docs/reproduce.md describes them.
"""

from __future__ import annotations

import sys

from lrmpc_ros.apps.reproduce.cli import main

if __name__ == "__main__":
    sys.exit(main())
