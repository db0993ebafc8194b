"""Closed-loop speed of the contraction controllers in MuJoCo (prints a table; not a test).

For each controller: task 1's plan flown for its full arrival time (about 10.1 s, 50,500
physics steps and control samples at the default 0.2 ms), no recording. Columns: geodesic
solve median / p99 (us, warm-started, timed inside the controller's fused step kernel, so
without any Python call overhead), the full control step median / p99 (geodesic +
estimator + law + Python glue, us, timed by the loop around ``command``), wall time and the
real-time factor of the whole loop (physics + callback + controller + logging), and the
process CPU time of the flight (the robust number on a shared machine: the wall time also
counts waiting for a core).

``--delay-ms`` and ``--motor-tau`` fly the input-delay and motor-lag paths of the loop;
``--repeats N`` flies each controller N times and keeps the fastest (by CPU time).

``--geodesic-warm-start previous|closer`` flies the controllers with that setting of
``ContractionSettings`` (default "closer": the warm start comes from the last sample or
from two samples ago, whichever has the closer endpoints, which is faster under the DE-CCM
chattering; "previous" always uses the last sample; the two agree within the solver
tolerance, not bitwise).

``--law min-norm|cancel`` flies them with that control law (docs/control-laws.md).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_closed_loop.py [--controllers ...]
[--law ...]``.
"""

from __future__ import annotations

import argparse
import functools
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from decm_mj.controllers import contraction
from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.settings import RunSettings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+", default=["de-ccm", "ccm", "rccm", "ad-ccm"])
    parser.add_argument("--task", default="task1")
    parser.add_argument("--control-dt", type=float, default=2e-4)
    parser.add_argument("--law", default="min-norm",
                        help="control law (decm_mj.controllers.law.LAWS; default min-norm)")
    parser.add_argument("--geodesic-warm-start", choices=contraction.GEODESIC_WARM_STARTS,
                        default=None, help="default: the controller setting's default")
    parser.add_argument("--delay-ms", type=float, default=0.0)
    parser.add_argument("--motor-tau", type=float, default=0.0)
    parser.add_argument("--filter-kf", type=float, default=None)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    if args.geodesic_warm_start is not None:
        # run_flight has no controller settings: build its controllers with this one
        contraction.make_controller = functools.partial(
            contraction.make_controller, geodesic_warm_start=args.geodesic_warm_start)
    run_flight(RunSettings(task=args.task, duration=0.2))  # compile / load caches once
    header = (f"{'controller':10s} {'geodesic med':>12s} {'geodesic p99':>12s} "
              f"{'step med':>9s} {'step p99':>9s} {'sim s':>6s} {'wall s':>7s} {'x real':>7s} "
              f"{'CPU s':>7s}")
    print(header)
    print("-" * len(header))
    for name in args.controllers:
        settings = RunSettings(task=args.task, controller=name, control_dt=args.control_dt,
                               law=args.law, delay_ms=args.delay_ms, motor_tau=args.motor_tau,
                               filter_kf=args.filter_kf)
        best = None
        for _ in range(max(1, args.repeats)):
            cpu = time.process_time()
            r = run_flight(settings)
            cpu = time.process_time() - cpu
            if best is None or cpu < best[0]:
                best = (cpu, r)
        cpu, r = best
        s = r.summary
        print(f"{name:10s} {s['geodesic_median_us']:12.1f} {s['geodesic_p99_us']:12.1f} "
              f"{s['controller_median_us']:9.1f} {s['controller_p99_us']:9.1f} "
              f"{s['duration_s']:6.2f} {s['wall_time_s']:7.2f} {s['realtime_factor']:7.2f} "
              f"{cpu:7.2f}")


if __name__ == "__main__":
    main()
