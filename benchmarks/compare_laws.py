"""The control laws side by side (docs/control-laws.md; prints a table, writes JSON lines).

Each row is one flight (``run_flight``, no recording) with every control sample logged
(log_dt = control_dt) so that the chatter and the late error are measured at the control
rate. Columns: status, J, final error, max error after 4 s (m, at the control rate), the
energy ratio max (the summary's), the thrust chatter (std of the sample-to-sample
increment of the commanded thrust, both rotors pooled, N; and of the applied thrust when it
differs), the control step median (us, timed by the loop around ``command``).

Run: ``nice -n 10 .venv/bin/python benchmarks/compare_laws.py --study base|kf|delay|delay-scan|
learning|motor|motor-kf|sensing [--tasks task1 task2 task3] [--laws min-norm cancel]
[--out FILE.jsonl]``.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.settings import RunSettings
from decm_mj.simulation.mjcf import PlantMismatch

LATE_S = 4.0

STUDIES = {
    "base": [("no learning", {})],
    "kf": [("k_f 30 (no delay)", {"filter_kf": 30.0})],
    "delay": [("delay 1 ms", {"delay_ms": 1.0}),
              ("delay 10 ms, k_f 30", {"delay_ms": 10.0, "filter_kf": 30.0}),
              ("delay 30 ms, k_f 30", {"delay_ms": 30.0, "filter_kf": 30.0})],
    "delay-scan": [(f"delay {d:g} ms, k_f 30", {"delay_ms": float(d), "filter_kf": 30.0})
                   for d in (15, 20, 25)],
    "learning": [(f"learning {m}", {"learning": m}) for m in ("poor", "moderate", "good")],
    "motor": [(f"motor tau {int(t * 1e3)} ms", {"motor_tau": t})
              for t in (0.005, 0.01, 0.02, 0.05)],
    "motor-kf": [(f"motor tau {int(t * 1e3)} ms, k_f 30", {"motor_tau": t, "filter_kf": 30.0})
                 for t in (0.005, 0.01, 0.02, 0.05)],
    "sensing": [("noise 1e-3", {"measurement_noise": 1e-3}),
                ("noise 1e-2", {"measurement_noise": 1e-2}),
                ("mass x1.1", {"mismatch": PlantMismatch(mass=1.1)}),
                ("inertia x1.2", {"mismatch": PlantMismatch(inertia=1.2)}),
                ("arm x0.9", {"mismatch": PlantMismatch(arm=0.9)}),
                ("disturbance x1.5", {"disturbance_scale": 1.5})],
}


def chatter(u: np.ndarray) -> float:
    """std of the sample-to-sample increment, both rotors pooled (N)."""
    return float(np.std(np.diff(u, axis=0))) if len(u) > 2 else float("nan")


def measure(label: str, law: str, task: str, kwargs: dict) -> dict:
    settings = RunSettings(task=task, law=law, log_dt=RunSettings().control_dt, **kwargs)
    return measure_settings(label, settings)


def measure_settings(label: str, settings: RunSettings) -> dict:
    task, law = settings.task, settings.law
    r = run_flight(settings)
    s, ro = r.summary, r.rollout
    err = np.hypot(ro.x[:, 0] - ro.x_ref[:, 0], ro.x[:, 1] - ro.x_ref[:, 1])
    late = err[ro.t - ro.t[0] >= LATE_S - 1e-9]
    return {
        "case": label, "task": task, "law": law, "status": s["status"],
        "reason": s.get("reason"), "end_time_s": s.get("end_time_s"),
        "cost_J": s["cost_J"], "final_error_m": s["final_position_error_m"],
        "max_error_after_4s_m": float(late.max()) if late.size else None,
        "max_error_after_1s_m": s["max_position_error_after_1s_m"],
        "energy_ratio_max": s["energy_bound_ratio_max"],
        "chatter_cmd_N": chatter(ro.u_cmd), "chatter_applied_N": chatter(ro.u),
        "step_median_us": s["controller_median_us"], "collided": s["collided"],
        "min_clearance_m": s["min_clearance_m"], "saturated": s["saturated_samples"],
        "rre_violations": s["rre_violations"], "realtime_factor": s["realtime_factor"],
    }


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", choices=sorted(STUDIES), default="base")
    p.add_argument("--tasks", nargs="+", default=["task1", "task2", "task3"])
    p.add_argument("--laws", nargs="+", default=["min-norm", "cancel"])
    p.add_argument("--out", default=None, help="append JSON lines to this file")
    args = p.parse_args()
    run_flight(RunSettings(duration=0.05))  # compile / load caches once
    print(f"{'case':22s} {'task':6s} {'law':9s} {'status':8s} {'J':>8s} {'final':>7s} "
          f"{'max>4s':>7s} {'E ratio':>8s} {'chatter':>8s} {'step us':>8s}")
    for label, kwargs in STUDIES[args.study]:
        for task in args.tasks:
            for law in args.laws:
                kw = dict(kwargs)
                row = measure(label, law, task, kw)
                print(f"{label:22s} {task:6s} {law:9s} {row['status']:8s} "
                      f"{row['cost_J']:8.2f} {_fmt(row['final_error_m'], '7.4f')} "
                      f"{_fmt(row['max_error_after_4s_m'], '7.4f')} "
                      f"{_fmt(row['energy_ratio_max'], '8.3f')} {row['chatter_cmd_N']:8.4f} "
                      f"{row['step_median_us']:8.1f}", flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
