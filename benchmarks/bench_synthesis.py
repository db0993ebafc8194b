"""Speed of the SOS metric synthesis at its default settings (prints a table; not a test).

``synthesize_sos(SosSettings())`` as the test suite runs it (tests/test_ccm.py checks its
certificate; its speed is measured here): wall and process CPU time, the certificate's
condition slack and the metric's condition number, best of ``--repeats`` runs.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_synthesis.py [--repeats N]``.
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
    args = parser.parse_args()
    print(f"{'run':>3s} {'wall s':>8s} {'CPU s':>8s} {'reported s':>10s} {'certified':>9s} "
          f"{'slack':>8s} {'cond':>8s}")
    for i in range(max(1, args.repeats)):
        wall, cpu = time.perf_counter(), time.process_time()
        result = synthesize_sos(SosSettings())
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        cert = result.certificate
        print(f"{i:3d} {wall:8.2f} {cpu:8.2f} {result.wall_time_s:10.2f} "
              f"{bool(cert['certified'])!s:>9s} {cert['condition_slack']:8.4f} "
              f"{result.metric.condition_number:8.2f}")


if __name__ == "__main__":
    main()
