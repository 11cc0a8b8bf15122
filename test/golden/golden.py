"""Golden runs: every shipped scenario x controller in-process, frozen to the bit.

    python test/golden/golden.py --save  [--jobs 2] [--only PATTERN]   # after a deliberate change
    python test/golden/golden.py --check [--jobs 2] [--only PATTERN]   # after a refactor

Each run goes through the command line (``lrmpc-launch --mode inprocess``), so the check
does not depend on where the code lives. A golden file holds the run's summary.json
without its wall-clock fields and a SHA-256 of every array of run.npz except the
wall-clock timings, so "equal" means every trajectory, every status code and every
summary number is bit-identical. ``test/test_golden.py`` checks a fast subset in
``make test``; the whole set takes a few minutes.
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from lrmpc_ros.apps.orchestrator.processes import find_executable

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
    "command_latency_us",
    "cpu_s",
}
TIMING_ARRAYS = {"solve_time_us", "step_time_us", "qp_time_us"}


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
        out = {"exit_code": res.returncode, "summary": _strip(summary)}
        if (Path(tmp) / "run.npz").exists():
            out["arrays"] = _array_digests(Path(tmp) / "run.npz")
        return out


def golden_path(scenario: str, controller: str) -> Path:
    return HERE / "runs" / f"{scenario}__{controller}.json"


def _diff(a, b, path="") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'golden' if k in a else 'new'}")
            else:
                out.extend(_diff(a[k], b[k], f"{path}.{k}"))
        return out
    if a != b:
        return [f"{path}: {a!r} -> {b!r}"]
    return []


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
    bad = 0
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
        diffs = _diff(json.loads(path.read_text()), res)
        print(f"{'same   ' if not diffs else 'DIFFERS'} {s} / {c}")
        for d in diffs[:20]:
            print(f"    {d}")
        bad += bool(diffs)
    if args.check:
        print(f"{len(cases) - bad} of {len(cases)} bit-identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
