"""Golden runs: every shipped scenario x controller in-process, frozen to the bit.

    python test/golden/golden.py --save  [--jobs 2] [--only PATTERN]   # after a deliberate change
    python test/golden/golden.py --check [--jobs 2] [--only PATTERN]   # after a refactor

Each run goes through the command line (``lrmpc-launch --mode inprocess``), so the check
does not depend on where the code lives. A golden file holds the run's summary.json
without its wall-clock fields and a SHA-256 of every array of run.npz except the
wall-clock timings, so "equal" means every trajectory, every status code and every
summary number is bit-identical. ``test/test_golden.py`` checks a fast subset in
``make test``; the whole set takes a few minutes.

Bit-identity holds on one kind of machine: numpy's SIMD kernels and OpenBLAS pick their
code by the CPU's features (AVX-512 or not), and those change the last bits. The search
of the robust K (Nelder-Mead, control/robust_design.py) used to end at a slightly
different gain on each (rmpc's v_d tube 373.11 / 373.33 / 374.39 V seen, lrmpc's THD on
the single-DG scenarios within 0.3 %, on eight-dg-droop 0.245 / 0.281 %); the shipped
designs are now stored (control/design_table.py), so only the last bits differ. A
golden file records the platform it was saved on
(:func:`platform_fingerprint`); on another platform the check compares the summary's
numbers to a relative 2 % (absolute 0.05; integers such as fallbacks and violations
exactly) and says that the array digests were not compared.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import math
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from lrmpc_ros.apps.orchestrator.processes import find_executable
from lrmpc_ros.control.design_table import platform_fingerprint

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CONTROLLERS = ("lrmpc", "rmpc", "mpc", "pi")
#: summary keys and record arrays that measure wall-clock time (never bit-identical)
TIMING_KEYS = {
    "wall_time_s",
    "startup_s",
    "wall_per_step_ms",
    "real_time_factor",
    "solve_time_us",
    "step_time_us",
    "qp_time_us",
    "deadline_misses",
    "post_step_us",
    "period_overruns",
    "command_latency_us",
    "cpu_s",
}
TIMING_ARRAYS = {"solve_time_us", "step_time_us", "qp_time_us", "post_step_us"}
#: another platform: summary numbers agree to this relative (and absolute) tolerance
CROSS_PLATFORM_RTOL = 0.02
CROSS_PLATFORM_ATOL = 0.05


def scenarios() -> list[str]:
    return sorted(p.stem for p in (ROOT / "config" / "scenarios").glob("*.yaml"))


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _array_digests(npz: Path) -> dict[str, str]:
    out = {}
    with np.load(npz, allow_pickle=False) as z:
        for key in sorted(z.files):
            if key.rsplit("/", 1)[-1] in TIMING_ARRAYS:
                continue
            a = np.ascontiguousarray(z[key])
            h = hashlib.sha256(str((a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
            out[key] = h.hexdigest()
    return out


def launch_command() -> list[str]:
    """lrmpc-launch as installed (a venv, or <prefix>/lib/lrmpc_ros of a colcon install),
    else its module."""
    exe = find_executable("lrmpc-launch")
    return [exe] if exe else [sys.executable, "-m", "lrmpc_ros.apps.orchestrator.cli"]


def run_one(scenario: str, controller: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="golden-") as tmp:
        cmd = launch_command() + [
            "--mode",
            "inprocess",
            "--quiet",
            "--no-figures",
            "--out",
            tmp,
            "--scenario",
            scenario,
            "--controller",
            controller,
        ]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        summary_path = Path(tmp) / "summary.json"
        if not summary_path.exists():
            return {"exit_code": res.returncode, "stderr": res.stderr.strip()[-2000:]}
        summary = json.loads(summary_path.read_text())
        out = {
            "exit_code": res.returncode,
            "summary": _strip(summary),
            "platform": platform_fingerprint(),
        }
        if (Path(tmp) / "run.npz").exists():
            out["arrays"] = _array_digests(Path(tmp) / "run.npz")
        return out


def golden_path(scenario: str, controller: str) -> Path:
    return HERE / "runs" / f"{scenario}__{controller}.json"


def _floats_close(a: float, b: float) -> bool:
    """Equal to CROSS_PLATFORM_RTOL / _ATOL (NaN equals NaN)."""
    both_nan = math.isnan(a) and math.isnan(b)
    return both_nan or math.isclose(a, b, rel_tol=CROSS_PLATFORM_RTOL, abs_tol=CROSS_PLATFORM_ATOL)


def _diff(a, b, path="", tolerant: bool = False) -> list[str]:
    """The differences between two JSON values; ``tolerant``: floats (also inside lists of
    the same length) compared by :func:`_floats_close`, everything else exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'golden' if k in a else 'new'}")
            else:
                out.extend(_diff(a[k], b[k], f"{path}.{k}", tolerant))
        return out
    if tolerant and isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        pairs = enumerate(zip(a, b, strict=True))
        return [d for i, (x, y) in pairs for d in _diff(x, y, f"{path}[{i}]", True)]
    if tolerant and isinstance(a, float) and isinstance(b, float) and _floats_close(a, b):
        return []
    if a != b:
        return [f"{path}: {a!r} -> {b!r}"]
    return []


def compare(expected: dict, got: dict) -> tuple[list[str], bool]:
    """(differences, bit-exact): bit for bit on the golden file's platform, else the
    summary to CROSS_PLATFORM_RTOL (the array digests are not compared)."""
    expected = dict(expected)
    got = dict(got)
    same_platform = expected.pop("platform", None) == got.pop("platform", None)
    if same_platform:
        return _diff(expected, got), True
    expected.pop("arrays", None)
    got.pop("arrays", None)
    return _diff(expected, got, tolerant=True), False


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", action="store_true")
    g.add_argument("--check", action="store_true")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--only", default="*", help="fnmatch pattern on 'scenario__controller'")
    args = p.parse_args(argv)
    cases = [
        (s, c) for s in scenarios() for c in CONTROLLERS if fnmatch.fnmatch(f"{s}__{c}", args.only)
    ]
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results = list(pool.map(lambda sc: run_one(*sc), cases))
    bad = bitwise = 0
    for (s, c), res in zip(cases, results, strict=True):
        path = golden_path(s, c)
        if args.save:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
            print(f"saved   {s} / {c}: exit {res['exit_code']}")
            continue
        if not path.exists():
            print(f"MISSING {s} / {c}: no golden file {path}")
            bad += 1
            continue
        diffs, exact = compare(json.loads(path.read_text()), res)
        how = "" if exact else " (another platform: summary to 2 %, arrays not compared)"
        print(f"{'same   ' if not diffs else 'DIFFERS'} {s} / {c}{how}")
        bitwise += exact and not diffs
        for d in diffs[:20]:
            print(f"    {d}")
        bad += bool(diffs)
    if args.check:
        print(f"{len(cases) - bad} of {len(cases)} the same, {bitwise} of them bit for bit")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
