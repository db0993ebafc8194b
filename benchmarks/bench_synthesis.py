"""Speed of the SOS metric synthesis and what its certificate needed (prints a table; not a test).

``synthesize_sos(SosSettings(...))`` as the test suite runs it (tests/test_ccm.py checks its
certificate; its speed is measured here): wall and process CPU time, the certificate's
condition slack and the metric's condition number, best of ``--repeats`` runs; then, for
the last run, each solve of each stage: its margin (1/s), the solver's status, the error
bound of the solver's Gram matrices, after refinement (when the check needed it), and the
solve and refinement times (s).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_synthesis.py [--repeats N]
[--smooth-to COND] [--tolerance TOL] [--max-margin M]``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from decm_mj.ccm import SosSettings, synthesize_sos


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--smooth-to", type=float, default=None)
    parser.add_argument("--tolerance", type=float, default=SosSettings.tolerance)
    parser.add_argument("--max-margin", type=float, default=SosSettings.max_margin)
    args = parser.parse_args()
    settings = SosSettings(smooth_condition_number=args.smooth_to, tolerance=args.tolerance,
                           max_margin=args.max_margin)
    print(f"{'run':>3s} {'wall s':>8s} {'CPU s':>8s} {'reported s':>10s} {'certified':>9s} "
          f"{'slack':>10s} {'cond':>8s}")
    for i in range(max(1, args.repeats)):
        wall, cpu = time.perf_counter(), time.process_time()
        result = synthesize_sos(settings)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        cert = result.certificate
        print(f"{i:3d} {wall:8.2f} {cpu:8.2f} {result.wall_time_s:10.2f} "
              f"{bool(cert['certified'])!s:>9s} {cert['condition_slack']:10.3e} "
              f"{result.metric.condition_number:8.4f}")
    stages = [("stage 1", cert["attempts"])]
    if "stage1_attempts" in cert:
        stages = [("stage 1", cert["stage1_attempts"]), ("smoothing", cert["attempts"])]
    print(f"\n{'stage':>9s} {'margin':>9s} {'status':>18s} {'solver err':>10s} "
          f"{'refined':>9s} {'certified':>9s} {'solve s':>7s} {'refine s':>8s}")
    for label, attempts in stages:
        for a in attempts:
            refined = f"{a['error_bound']:9.2e}" if a["refined"] else f"{'-':>9s}"
            print(f"{label:>9s} {a['margin']:9.2e} {a['solver_status']:>18s} "
                  f"{a['solver_error_bound']:10.2e} {refined} {a['certified']!s:>9s} "
                  f"{a['solve_time_s']:7.2f} {a['refine_time_s']:8.2f}")


if __name__ == "__main__":
    main()
