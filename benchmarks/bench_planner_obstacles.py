"""Planning time and memory against the number of obstacles (prints a table).

Task 1's plan (start (2, 0), goal (8, 10), the default settings) with ``n`` obstacles: the
three of the reference scene plus ``n - 3`` small ones (radius 0.1 m) beyond the state box
(p_x in [16.5, 40] m), so the NLP carries every obstacle's constraints at every collocation
point while the plan itself stays the reference one. Each ``n`` is planned in its own fresh
process (in-process solve, ``isolated=False``), whose peak resident memory is reported.

Columns: build (s, the Opti problem in Python), to 1st iter (s from the build's end to
Ipopt's first iteration: casadi's expansion and derivatives, during which nothing returns
to Python), solve (s, Ipopt in all), iterations, the longest gap between two iterations (s),
peak RSS (MB), Ipopt's status.

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_planner_obstacles.py [--counts 10 50 100
300 1000]``. The numbers depend on the load of the machine: it is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

_ONE = r"""
import json, resource, sys, time
import numpy as np
from decm_mj.params import OBSTACLES, Obstacle, QuadrotorParams
from decm_mj.planning import planner as P

n = int(sys.argv[1])
rng = np.random.default_rng(0)
obstacles = list(OBSTACLES) + [
    Obstacle(f"far{i}", float(rng.uniform(16.5, 40.0)), float(rng.uniform(-20.0, 35.0)), 0.1)
    for i in range(max(0, n - len(OBSTACLES)))]
s, m, p = P.PlannerSettings(), P.as_model(None), QuadrotorParams()
req = P._check_request((2.0, 0.0), (8.0, 10.0), m, s, p, obstacles)
t0 = time.perf_counter()
pr = P._transcribe(m, s, p, obstacles, req, time_limit_s=3600.0)
t1 = time.perf_counter()
marks = []
pr.opti.callback(lambda i: marks.append(time.perf_counter()))
try:
    status = pr.opti.solve().stats()["return_status"]
except RuntimeError:
    status = pr.opti.stats().get("return_status")
t2 = time.perf_counter()
gaps = np.diff(marks) if len(marks) > 1 else np.array([float("nan")])
print(json.dumps({"n": n, "build": t1 - t0, "first": (marks[0] - t1) if marks else None,
                  "solve": t2 - t1, "iterations": len(marks), "gap": float(gaps.max()),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "status": status}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[3, 10, 50, 100, 300, 1000])
    args = parser.parse_args()
    print(f"task 1, default settings; load average {os.getloadavg()[0]:.1f} at the start, "
          f"{os.cpu_count()} CPUs")
    header = (f"{'obstacles':>9s} {'build s':>8s} {'to 1st iter s':>13s} {'solve s':>8s} "
              f"{'iter':>5s} {'max gap s':>9s} {'peak MB':>8s}  status")
    print(header)
    print("-" * len(header))
    for n in args.counts:
        done = subprocess.run([sys.executable, "-c", _ONE, str(n)], capture_output=True,
                              text=True, check=True)
        r = json.loads(done.stdout.strip().splitlines()[-1])
        first = float("nan") if r["first"] is None else r["first"]
        print(f"{r['n']:9d} {r['build']:8.2f} {first:13.2f} {r['solve']:8.2f} "
              f"{r['iterations']:5d} {r['gap']:9.3f} {r['rss_mb']:8.0f}  {r['status']}",
              flush=True)


if __name__ == "__main__":
    main()
