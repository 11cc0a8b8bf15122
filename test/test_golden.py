"""The shipped behaviour, frozen: a fast subset of the golden runs (test/golden/golden.py).

A refactor must leave every trajectory bit-identical. A deliberate change of behaviour
re-saves the golden files (``python test/golden/golden.py --save``) in the same commit,
with the reason in its message; the whole set is checked with ``--check``.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("golden", HERE / "golden" / "golden.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)

CASES = [("single-dg-harmonic", c) for c in golden.CONTROLLERS] + [("single-dg-cpl", "lrmpc")]


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "controller"), CASES)
def test_run_is_bit_identical_to_golden(scenario, controller):
    expected = json.loads(golden.golden_path(scenario, controller).read_text())
    got = golden.run_one(scenario, controller)
    assert got["exit_code"] == expected["exit_code"], got.get("stderr")
    diffs = golden._diff(expected, got)
    assert not diffs, "\n".join(diffs[:20])


def test_every_shipped_case_has_a_golden_file():
    missing = [
        f"{s}__{c}"
        for s in golden.scenarios()
        for c in golden.CONTROLLERS
        if not golden.golden_path(s, c).exists()
    ]
    assert not missing
