"""Campaign throughput: flights per minute on 1 and 2 local workers and on Ray (prints a table).

The same campaign on every executor: task 1, DE-CCM, ``--flights`` seeds (default 12) with
start_noise 0.3 m, ``--duration`` s each (default 3), no recordings, into a fresh directory
(so nothing is skipped). The wall time is the whole ``run_campaign`` call (pool or Ray start,
plan lookup, flights, table, report), the honest cost a user sees. Beside it: the median
per-flight real-time factor inside the workers, and the closed loop's real-time factor of
one in-process flight of the same settings (no pool, no other flight running beside it).

Run: ``nice -n 10 .venv/bin/python benchmarks/bench_campaign.py [--flights 12] [--duration 3]
[--executors pool1 pool2 ray]``. The numbers depend on the load of the machine: the load
average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from decm_mj.experiments.campaign import run_campaign
from decm_mj.experiments.flight import run_flight
from decm_mj.experiments.settings import RunSettings

EXECUTORS = {"pool1": {"jobs": 1}, "pool2": {"jobs": 2}, "ray": {"jobs": 2, "ray": "local"}}


def campaign_spec(flights: int, duration: float) -> dict:
    return {"name": "bench", "base": {"task": "task1", "controller": "de-ccm",
                                      "duration": duration, "start_noise": 0.3},
            "grid": {"seed": list(range(flights))}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=12)
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--executors", nargs="+", choices=tuple(EXECUTORS),
                        default=list(EXECUTORS))
    args = parser.parse_args()
    single = RunSettings(task="task1", duration=args.duration, start_noise=0.3)
    run_flight(RunSettings(task="task1", duration=0.2))  # compile / load caches once
    loop = run_flight(single).summary
    spec = campaign_spec(args.flights, args.duration)
    print(f"{args.flights} flights of {args.duration:g} s (task 1, DE-CCM), load average "
          f"{os.getloadavg()[0]:.1f} at the start, {os.cpu_count()} CPUs")
    header = (f"{'executor':10s} {'wall s':>7s} {'flights/min':>11s} {'x real (worker)':>15s} "
              f"{'statuses':>20s}")
    print(header)
    print("-" * len(header))
    for name in args.executors:
        with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
            tic = time.perf_counter()
            table = run_campaign(spec, tmp, record="none", progress=False, report=False,
                                 log=lambda *_: None, **EXECUTORS[name])
            wall = time.perf_counter() - tic
        rows = table.to_pylist()
        rtf = statistics.median(r["realtime_factor"] for r in rows)
        statuses = ",".join(f"{s}={sum(r['status'] == s for r in rows)}"
                            for s in sorted({r["status"] for r in rows}))
        print(f"{name:10s} {wall:7.1f} {60 * len(rows) / wall:11.1f} {rtf:15.2f} {statuses:>20s}")
    print(f"closed loop, one in-process flight: {loop['realtime_factor']:.2f}x real time "
          f"({loop['duration_s']:.2f} s simulated in {loop['wall_time_s']:.2f} s); load average "
          f"{os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
