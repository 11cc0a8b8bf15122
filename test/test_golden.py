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
    """Bit for bit on the platform the golden files were saved on; on another, the summary
    to 2 % (golden.py: the offline K search ends at a slightly different gain there)."""
    expected = json.loads(golden.golden_path(scenario, controller).read_text())
    got = golden.run_one(scenario, controller)
    assert got["exit_code"] == expected["exit_code"], got.get("stderr")
    diffs, _ = golden.compare(expected, got)  # bit for bit on the golden's platform
    assert not diffs, "\n".join(diffs[:20])


def test_another_platform_compares_the_summary_to_a_tolerance():
    expected = {
        "exit_code": 0,
        "summary": {"thd": 2.840576202830787, "fallbacks": 0},
        "arrays": {"u": "aa"},
        "platform": {"cpu_features": ["AVX512F"]},
    }
    near = {**expected, "summary": {"thd": 2.84057620283077, "fallbacks": 0}, "arrays": {"u": "bb"}}
    here = {**near, "platform": golden.platform_fingerprint()}
    assert golden.compare(expected, here) == ([], False)
    assert golden.compare({**expected, "platform": here["platform"]}, here)[0]  # bits differ
    far = {**here, "summary": {"thd": 2.95, "fallbacks": 0}}
    assert golden.compare(expected, far)[0] == [".summary.thd: 2.840576202830787 -> 2.95"]
    more = {**here, "summary": {"thd": 2.840576202830787, "fallbacks": 1}}
    assert golden.compare(expected, more)[0] == [".summary.fallbacks: 0 -> 1"]


def test_every_shipped_case_has_a_golden_file():
    missing = [
        f"{s}__{c}"
        for s in golden.scenarios()
        for c in golden.CONTROLLERS
        if not golden.golden_path(s, c).exists()
    ]
    assert not missing
