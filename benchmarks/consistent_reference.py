"""The plan's own interpolant against the consistent reference (docs/planner.md's table).

    python benchmarks/consistent_reference.py --out DIR [--learning none good] [--no-flights]

Part 1, no flights: per task 1-3 and learning case, the unmatched defect
||(I - B B^+)(xdot* - F_l(x*, u*))|| (2-norm over the rows p_x, p_z, phi, v_x) and its
M-weighted form sqrt(e^T M(x*) e) (M = W^{-1} of the default metric), largest in the plan's
first second, in between and in its last second, of ``--reference plan`` (the collocation
interpolant held at the goal) and ``--reference consistent``, on a 0.05 ms grid; and what
the re-integration moved (largest position and input difference from the plan, inputs
clipped to U).

Part 2, flights (``decm-mj run --task T --learning L --law W --reference R --log-dt 0.0002``,
W = min-norm and cancel, into ``DIR/flights``; finished flights are reused, rollouts deleted
after reading unless ``--keep-rollouts``): plan cost J, flown J, final error, max error after
4 s, the certificate's ratio_max and the conclusion's largest ratio in the plan's last
second, from the rollout logged at every control sample.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("task1", "task2", "task3")
LAWS = ("min-norm", "cancel")
REFERENCES = ("plan", "consistent")


def defect_rows(learning: str) -> list[dict]:
    from decm_mj.ccm.metric import load_metric
    from decm_mj.dynamics.defect import metric_norm, unmatched_defect
    from decm_mj.experiments.resolve import resolve
    from decm_mj.experiments.settings import RunSettings
    from decm_mj.planning.reference import held_at_goal

    metric = load_metric()
    rows = []
    for task in TASKS:
        flight = resolve(RunSettings(task=task, learning=learning, reference="consistent"))
        learned, made = flight.learned_model, flight.plan_request.make()
        traj, consistent = made.result.trajectory, made.reference
        t_a = traj.t_final
        t = np.linspace(0.0, t_a, round(t_a / 5e-5) + 1)
        windows = {"first": t < 1.0, "middle": (t >= 1.0) & (t < t_a - 1.0),
                   "last": t >= t_a - 1.0}
        row = {"task": task, "learning": learning, "T_a": t_a,
               **{k: consistent.info[k] for k in ("position_shift_max_m", "input_shift_max_N",
                                                  "input_clipped_intervals",
                                                  "input_excess_max_N", "extension_s")}}
        for name, ref in (("plan", held_at_goal(traj, learned)), ("consistent", consistent)):
            e = unmatched_defect(ref, t, learned)
            plain = np.linalg.norm(e, axis=1)
            weighted = metric_norm(e, metric.M(ref.sample(t)[0]))
            for w, mask in windows.items():
                row[f"{name}_{w}"] = float(plain[mask].max())
                row[f"{name}_{w}_M"] = float(weighted[mask].max())
        rows.append(row)
    return rows


def _flight_dir(out: Path, task: str, learning: str, law: str, reference: str) -> Path:
    return out / "flights" / f"{task}-{learning}-{law}-{reference}"


def fly(out: Path, task: str, learning: str, law: str, reference: str,
        keep_rollouts: bool) -> dict:
    """One flight at every control sample, reduced to its numbers (cached as result.json)."""
    folder = _flight_dir(out, task, learning, law, reference)
    result_file = folder / "result.json"
    if result_file.is_file():
        return json.loads(result_file.read_text())
    folder.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        [sys.executable, "-m", "decm_mj.cli", "run", "--task", task, "--learning", learning,
         "--law", law, "--reference", reference, "--log-dt", "0.0002", "--out", str(folder),
         "--no-recording", "--quiet", "--overwrite"],
        capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{folder.name}: decm-mj run exited {proc.returncode}:\n"
                           f"{proc.stderr}")
    from decm_mj.simulation.certificate import (
        CertificateSettings,
        certificate_trace,
        rollout_per_sample,
    )
    from decm_mj.simulation.rollout import Rollout

    summary = json.loads((folder / "summary.json").read_text())
    rollout = Rollout.load(folder / "rollout.npz")
    conclusion = summary["certificate"]["conclusion"]
    trace = certificate_trace(rollout_per_sample(rollout), float(rollout.t[0]),
                              float(conclusion["rate"]),
                              CertificateSettings(floor_m=conclusion["floor_m"]))
    t_a = summary["arrival_time_s"]
    last = (trace["t"] >= t_a - 1.0) & np.isfinite(trace["ratio"])
    result = {"task": task, "learning": learning, "law": law, "reference": reference,
              "status": summary["status"], "plan_cost_J": summary["plan_cost_J"],
              "cost_J": summary["cost_J"],
              "final_m": summary["final_position_error_m"],
              "after_4s_m": summary["max_position_error_after_4s_m"],
              "ratio_max": conclusion["ratio_max"],
              "ratio_last_second": float(trace["ratio"][last].max()) if last.any() else None,
              "first_violation_s": conclusion["first_violation_s"]}
    result_file.write_text(json.dumps(result, indent=1) + "\n")
    if not keep_rollouts:
        (folder / "rollout.npz").unlink()
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--learning", nargs="+", default=["none", "good"])
    parser.add_argument("--no-flights", action="store_true")
    parser.add_argument("--keep-rollouts", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    print("| task | learning | window | plan: unmatched defect (M-weighted) | consistent: "
          "unmatched defect (M-weighted) |")
    print("|---|---|---|---|---|")
    shifts = []
    for learning in args.learning:
        for r in defect_rows(learning):
            for w in ("first", "middle", "last"):
                label = {"first": "first second", "middle": "1 s .. T_a - 1 s",
                         "last": "last second"}[w]
                print(f"| {r['task']} | {learning} | {label} | {r[f'plan_{w}']:.2g} "
                      f"({r[f'plan_{w}_M']:.2g}) | {r[f'consistent_{w}']:.2g} "
                      f"({r[f'consistent_{w}_M']:.2g}) |")
            shifts.append(r)
    print()
    print("| task | learning | largest position difference | largest input difference | "
          "inputs clipped to U | extension past T_a |")
    print("|---|---|---|---|---|---|")
    for r in shifts:
        clipped = (f"{r['input_clipped_intervals']} ms (by up to "
                   f"{r['input_excess_max_N'] * 1e3:.2f} mN)"
                   if r["input_clipped_intervals"] else "none")
        print(f"| {r['task']} | {r['learning']} | {r['position_shift_max_m'] * 1e3:.2f} mm | "
              f"{r['input_shift_max_N'] * 1e3:.2f} mN | {clipped} | {r['extension_s']:.0f} s |")
    if args.no_flights:
        return 0
    jobs = [(args.out, t, lc, w, ref, args.keep_rollouts) for lc in args.learning
            for t in TASKS for w in LAWS for ref in REFERENCES]
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(lambda j: fly(*j), jobs))
    print()
    print("| task | learning | law | reference | status | plan J | flown J | final error | "
          "max error after 4 s | ratio_max | ratio in the last second | first violation |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        last = "n/a" if r["ratio_last_second"] is None else f"{r['ratio_last_second']:.3g}"
        first = "none" if r["first_violation_s"] is None else f"{r['first_violation_s']:.2f} s"
        print(f"| {r['task']} | {r['learning']} | {r['law']} | {r['reference']} | "
              f"{r['status']} | {r['plan_cost_J']:.2f} | {r['cost_J']:.2f} | "
              f"{r['final_m'] * 1e3:.2f} mm | {r['after_4s_m']:.4f} m | "
              f"{r['ratio_max']:.3g} | {last} | {first} |")
    print()
    print("flown J, consistent against plan (%):")
    for lc in args.learning:
        for t in TASKS:
            for w in LAWS:
                j = {r["reference"]: r["cost_J"] for r in results
                     if (r["task"], r["learning"], r["law"]) == (t, lc, w)}
                print(f"  {t} {lc} {w}: {100 * (j['consistent'] / j['plan'] - 1):+.3f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
