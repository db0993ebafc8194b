"""Fly the reference flights twice, with two sets of extra flags, and print how they differ.

    python benchmarks/compare_flights.py --out DIR --before "--reference plan" [--after ""]
        [--check-before] [NAME ...]

Each flight of ``benchmarks/reference_flights.py`` (or the NAMEs given) is flown with its
flags plus ``--before`` into ``DIR/before/NAME`` and plus ``--after`` into ``DIR/after/NAME``
(``--no-recording``); a folder that already holds a finished flight (its summary.json) is
reused. The table gives per flight: the statuses, the largest position difference
||(p_x, p_z)_after - (p_x, p_z)_before|| over the logged samples both flights reached (m),
the largest energy difference |E_after - E_before| there, the costs J and their difference,
and the final position errors; the last line the largest of each column. With
``--check-before`` the "before" rollouts are also compared bitwise with the recorded
reference flights (tests/data/reference_flights.json): then "before" is today's recorded
behaviour, whatever the code became.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_flights import FLIGHTS, REFERENCE_FILE, ROOT, array_hashes


def fly(name: str, extra: list[str], out: Path) -> Path:
    """Fly flight ``name`` with ``extra`` flags into ``out`` (kept if already finished)."""
    if (out / "summary.json").is_file() and (out / "rollout.npz").is_file():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", *FLIGHTS[name], *extra,
                           "--out", str(out), "--no-recording", "--quiet", "--overwrite"],
                          capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{name}: decm-mj run exited {proc.returncode}:\n{proc.stderr}")
    return out


def difference(before: Path, after: Path) -> dict:
    """The differences between two flights' rollouts and summaries."""
    sb = json.loads((before / "summary.json").read_text())
    sa = json.loads((after / "summary.json").read_text())
    with np.load(before / "rollout.npz") as zb, np.load(after / "rollout.npz") as za:
        tb, ta = zb["t"], za["t"]
        n = min(tb.size, ta.size)
        if not np.allclose(tb[:n], ta[:n], rtol=0, atol=1e-9):
            raise ValueError(f"{before} and {after} are not logged at the same times")
        dp = np.hypot(*(za["x"][:n, :2] - zb["x"][:n, :2]).T)
        de = np.abs(za["energy"][:n] - zb["energy"][:n])
        de = de[np.isfinite(de)]
    return {"status": (sb["status"], sa["status"]),
            "position_m": float(dp.max()), "energy": float(de.max()) if de.size else None,
            "J": (sb["cost_J"], sa["cost_J"]), "dJ": sa["cost_J"] - sb["cost_J"],
            "final_m": (sb["final_position_error_m"], sa["final_position_error_m"])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="flights (default: all reference flights)")
    parser.add_argument("--out", required=True, type=Path, help="folder of the rollouts")
    parser.add_argument("--before", default="", help="extra flags of the 'before' flights")
    parser.add_argument("--after", default="", help="extra flags of the 'after' flights")
    parser.add_argument("--check-before", action="store_true",
                        help="compare the 'before' rollouts bitwise with the recorded "
                        "reference flights")
    parser.add_argument("--jobs", type=int, default=2, help="flights in parallel")
    args = parser.parse_args(argv)
    names = args.names or list(FLIGHTS)
    unknown = [n for n in names if n not in FLIGHTS]
    if unknown:
        parser.error(f"unknown flights {unknown}; valid: {', '.join(FLIGHTS)}")
    jobs = [(n, shlex.split(args.before), args.out / "before" / n) for n in names]
    jobs += [(n, shlex.split(args.after), args.out / "after" / n) for n in names]
    with ThreadPoolExecutor(args.jobs) as pool:
        list(pool.map(lambda j: fly(*j), jobs))
    problems = []
    if args.check_before:
        recorded = json.loads(REFERENCE_FILE.read_text())
        for n in names:
            got = array_hashes(args.out / "before" / n / "rollout.npz")
            changed = [a for a, h in recorded[n]["arrays"].items() if got.get(a) != h]
            if changed:
                problems.append(f"{n}: 'before' differs from the recorded flight in "
                                f"{', '.join(changed)}")
    rows = {n: difference(args.out / "before" / n, args.out / "after" / n) for n in names}
    print(f"before flags: {args.before!r}; after flags: {args.after!r}")
    print(f"{'flight':20s} {'status before/after':22s} {'max dpos m':>11s} {'max dE':>10s} "
          f"{'J before':>9s} {'J after':>9s} {'dJ':>8s} {'final m before/after':>21s}")
    for n, r in rows.items():
        e = "n/a" if r["energy"] is None else f"{r['energy']:.3g}"
        print(f"{n:20s} {'/'.join(r['status']):22s} {r['position_m']:11.3g} {e:>10s} "
              f"{r['J'][0]:9.3f} {r['J'][1]:9.3f} {r['dJ']:+8.3f} "
              f"{r['final_m'][0]:10.4f}/{r['final_m'][1]:.4f}")
    energies = [r["energy"] for r in rows.values() if r["energy"] is not None]
    print(f"{'largest':20s} {'':22s} {max(r['position_m'] for r in rows.values()):11.3g} "
          f"{max(energies) if energies else float('nan'):10.3g} {'':9s} {'':9s} "
          f"{max(abs(r['dJ']) for r in rows.values()):8.3f}")
    if args.check_before:
        print("before = the recorded reference flights, bitwise" if not problems
              else "\n".join(problems))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
