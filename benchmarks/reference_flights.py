"""Reference flights: a fixed set of ``decm-mj run`` invocations whose rollouts must stay
bitwise the same across refactors (or change for a reason the docs state).

    python benchmarks/reference_flights.py record           # fly them, write the reference file
    python benchmarks/reference_flights.py check            # fly them again, compare, print a table
    python benchmarks/reference_flights.py record --quick   # the same for the quick set
    python benchmarks/reference_flights.py check --quick

The reference file (``tests/data/reference_flights.json``) keeps, per flight, its flags, the
SHA-256 of every array of its ``rollout.npz``, its status and a few summary numbers. ``check``
compares every array that the reference lists (a rollout may gain new arrays) and exits 1 on
a difference. The quick set (:data:`QUICK_FLIGHTS`, three one-second flights, kept in
``tests/data/reference_flights_quick.json``) runs in the default test suite
(``tests/test_reference_flights.py``); the full set is marked slow (``make test-slow``).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
REFERENCE_FILE = ROOT / "tests" / "data" / "reference_flights.json"

#: name -> the flags of ``decm-mj run`` (besides --out, --no-recording and --quiet).
FLIGHTS: dict[str, list[str]] = {
    "de-ccm-task1": ["--task", "task1"],
    "de-ccm-task2": ["--task", "task2"],
    "de-ccm-task3": ["--task", "task3"],
    "cancel-task1": ["--task", "task1", "--law", "cancel"],
    "cancel-task2": ["--task", "task2", "--law", "cancel"],
    "cancel-task3": ["--task", "task3", "--law", "cancel"],
    "ccm-task1": ["--task", "task1", "--controller", "ccm"],
    "rccm-task1": ["--task", "task1", "--controller", "rccm"],
    "ad-ccm-task1": ["--task", "task1", "--controller", "ad-ccm"],
    "lqr-task1": ["--task", "task1", "--controller", "lqr"],
    "delay10-kf30-task1": ["--task", "task1", "--delay-ms", "10", "--filter-kf", "30"],
    "ode-task1": ["--task", "task1", "--backend", "ode"],
    "good-task1": ["--task", "task1", "--learning", "good"],
    "moderate-task2": ["--task", "task2", "--learning", "moderate"],
    "noise-task1": ["--task", "task1", "--measurement-noise", "0.001", "--seed", "3"],
    "motor-lag-task1": ["--task", "task1", "--motor-tau", "0.02", "--filter-kf", "30"],
}
#: The quick set (default test suite): one-second flights on three paths (the default
#: controller; the cancel law with a learned model; LQR on the ODE plant).
QUICK_FLIGHTS: dict[str, list[str]] = {
    "de-ccm-task1-1s": ["--task", "task1", "--duration", "1"],
    "cancel-good-task2-1s": ["--task", "task2", "--law", "cancel", "--learning", "good",
                             "--duration", "1"],
    "lqr-ode-task3-1s": ["--task", "task3", "--controller", "lqr", "--backend", "ode",
                         "--duration", "1"],
}
QUICK_REFERENCE_FILE = ROOT / "tests" / "data" / "reference_flights_quick.json"
#: summary numbers kept beside the hashes (to say what changed when a hash does)
SUMMARY_FIELDS = ("status", "cost_J", "final_position_error_m", "min_clearance_m",
                  "duration_s")


def _decm_mj() -> list[str]:
    return [sys.executable, "-m", "decm_mj.cli"]


def array_hashes(path: Path) -> dict[str, str]:
    """SHA-256 of each array of an .npz (its dtype, shape and bytes)."""
    out = {}
    with np.load(path, allow_pickle=False) as z:
        for name in sorted(z.files):
            a = np.ascontiguousarray(z[name])
            h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
            out[name] = h.hexdigest()
    return out


def fly(name: str) -> dict:
    """Fly one reference flight in a temporary folder; its flags, hashes and numbers."""
    flags = {**FLIGHTS, **QUICK_FLIGHTS}[name]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / name
        proc = subprocess.run([*_decm_mj(), "run", *flags, "--out", str(out),
                               "--no-recording", "--quiet"], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
        if proc.returncode not in (0, 1):
            raise RuntimeError(f"{name}: decm-mj run exited {proc.returncode}:\n{proc.stderr}")
        summary = json.loads((out / "summary.json").read_text())
        return {"flags": flags, "arrays": array_hashes(out / "rollout.npz"),
                "summary": {k: summary.get(k) for k in SUMMARY_FIELDS},
                "wall_time_s": summary.get("wall_time_s")}


def fly_all(names, jobs: int = 2) -> dict[str, dict]:
    with ThreadPoolExecutor(jobs) as pool:
        return dict(zip(names, pool.map(fly, names), strict=True))


def compare(reference: dict[str, dict], flown: dict[str, dict]) -> list[str]:
    """One line per flight whose arrays differ from the reference (empty: all equal)."""
    problems = []
    for name, ref in reference.items():
        got = flown[name]["arrays"]
        changed = [a for a, h in ref["arrays"].items() if got.get(a) != h]
        if changed:
            problems.append(f"{name}: arrays changed: {', '.join(changed)} "
                            f"(summary then {ref['summary']}, now {flown[name]['summary']})")
    return problems


def main(argv: list[str], reference_file: Path | None = None) -> int:
    """``record`` or ``check`` (default), ``--quick`` for the quick set, then optional flight
    names; ``reference_file`` replaces the set's reference file (a test's own copy)."""
    quick = "--quick" in argv
    argv = [a for a in argv if a != "--quick"]
    mode = argv[0] if argv else "check"
    if mode not in ("record", "check"):
        print(f"unknown mode {mode!r}: record or check", file=sys.stderr)
        return 2
    flights = QUICK_FLIGHTS if quick else FLIGHTS
    names = list(flights) if len(argv) < 2 else argv[1:]
    unknown = [n for n in names if n not in flights]
    if unknown:
        print(f"unknown flight {unknown[0]!r}; valid: {', '.join(flights)}", file=sys.stderr)
        return 2
    path = reference_file or (QUICK_REFERENCE_FILE if quick else REFERENCE_FILE)
    flown = fly_all(names)
    if mode == "record":
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(flown, indent=1) + "\n")
        print(f"wrote {len(flown)} reference flights to {path}")
        return 0
    reference = json.loads(path.read_text())
    reference = {k: v for k, v in reference.items() if k in flown}
    print(f"{'flight':22s} {'status':10s} {'cost_J':>9s} {'final m':>9s}  bitwise")
    problems = compare(reference, flown)
    for name, f in flown.items():
        same = not any(p.startswith(f"{name}:") for p in problems)
        s = f["summary"]
        print(f"{name:22s} {s['status']:10s} {s['cost_J']:9.3f} "
              f"{s['final_position_error_m']:9.4f}  {'equal' if same else 'CHANGED'}")
    for p in problems:
        print(p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
