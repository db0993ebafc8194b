"""The law's robust term: the paper's (discontinuous at x = x*) against the boundary layer,
side by side on tasks 1-3 (docs/control-laws.md, *The robust term*).

    python benchmarks/robust_term.py [--law cancel] [--floors 0.001 0.01 0.02] [--tasks ...]

Each flight is logged at every control sample (``--log-dt 0.0002``); per flight the table
gives the certificate's verdict and largest ratio, the share of samples whose held input
still satisfies the RRE condition at the end of its hold interval, the chatter (the std of
the command's change per sample after 4 s, N), the cost J and the final error. The boundary
layer's width is derived from the certificate floor, so each floor is flown with both terms.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def fly(task: str, law: str, term: str, floor: float, out: Path) -> dict:
    flags = ["--task", task, "--law", law, "--robust-term", term, "--certificate-floor-m",
             str(floor), "--log-dt", "0.0002", "--no-recording", "--quiet", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-m", "decm_mj.cli", "run", *flags],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode not in (0, 1):
        raise RuntimeError(proc.stderr)
    s = json.loads((out / "summary.json").read_text())
    with np.load(out / "rollout.npz") as z:
        t, u = z["t"], z["u_cmd"]
    late = t >= t[0] + 4.0
    chatter = float(np.std(np.diff(u[late], axis=0))) if late.sum() > 2 else float("nan")
    c = s["certificate"]
    eoh = (c["diagnostics"] or {}).get("end_of_hold") or {}
    return {"task": task, "term": term, "floor_mm": floor * 1e3, "status": s["status"],
            "held": c["held"], "code": c["reason_code"],
            "ratio_max": c["conclusion"]["ratio_max"], "end_of_hold_share": eoh.get("held_share"),
            "chatter_N": chatter, "cost_J": s["cost_J"],
            "final_mm": 1e3 * s["final_position_error_m"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--law", default="cancel")
    ap.add_argument("--tasks", nargs="+", default=["task1", "task2", "task3"])
    ap.add_argument("--floors", nargs="+", type=float, default=[0.001, 0.01, 0.02])
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for floor in args.floors:
            for task in args.tasks:
                for term in ("paper", "boundary-layer"):
                    rows.append(fly(task, args.law, term, floor,
                                    Path(tmp) / f"{task}-{term}-{floor}"))
    print("| floor (mm) | task | robust term | status | held | ratio max | end-of-hold share |"
          " chatter (N) | J | final (mm) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        share = r["end_of_hold_share"]
        print(f"| {r['floor_mm']:g} | {r['task']} | {r['term']} | {r['status']} | "
              f"{r['held']} ({r['code']}) | {r['ratio_max']:.4g} | "
              f"{'n/a' if share is None else f'{100 * share:.1f} %'} | {r['chatter_N']:.4g} | "
              f"{r['cost_J']:.2f} | {r['final_mm']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
