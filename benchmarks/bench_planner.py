"""Planner benchmark: plan every task from scratch (no cache) and print a table.

    .venv/bin/python benchmarks/bench_planner.py [--margin body|paper|M] [--true-d]
        [--network 256,256,64,8] [--segments 60]

Columns: cost J = int ||u||^2 dt + 5 T_a, arrival time T_a (s), Ipopt iterations, Ipopt
wall time (s), total time including the checks (s), open-loop position deviation under
u* (m, RK4 1 ms), minimum point clearance beyond the radius (m) and of the vehicle
rectangle (m). ``--true-d`` adds the plans with the true d(x) (sign -1) for task1-3;
``--network`` times a random softplus network of the given hidden widths (inputs
p_x, p_z, v_x, v_z) as the planning model for task1.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from decm_mj.params import EXPLORATION_TASKS, NAVIGATION_TASKS
from decm_mj.planning.model import MLPDisturbanceModel, PaperDisturbanceModel
from decm_mj.planning.planner import PlannerSettings, plan_task

HEADER = (f"{'task':10s} {'model':26s} {'J':>8s} {'T_a':>7s} {'iter':>5s} {'solve':>6s} "
          f"{'total':>6s} {'OL dev':>8s} {'clear':>7s} {'vehicle':>8s}")


def _row(name: str, model, settings: PlannerSettings) -> str:
    t0 = time.perf_counter()
    r = plan_task(name, model, settings)
    total = time.perf_counter() - t0
    f = r.feasibility
    return (f"{name:10s} {r.model[:26]:26s} {r.cost_J:8.2f} {r.arrival_time_s:7.3f} "
            f"{r.iterations:5d} {r.solve_time_s:6.2f} {total:6.2f} "
            f"{f.max_position_deviation_m:8.4f} {f.min_point_clearance_m:7.4f} "
            f"{f.min_vehicle_clearance_m:8.4f}")


def _random_network(hidden: list[int], seed: int = 0) -> MLPDisturbanceModel:
    rng = np.random.default_rng(seed)
    sizes = [4, *hidden, 2]
    ws = tuple(rng.normal(size=(sizes[i + 1], sizes[i])) / np.sqrt(sizes[i])
               for i in range(len(sizes) - 1))
    bs = tuple(0.1 * rng.normal(size=sizes[i + 1]) for i in range(len(sizes) - 1))
    return MLPDisturbanceModel(ws, bs, output_scale=0.3, name=f"mlp{'-'.join(map(str, hidden))}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--margin", default="body")
    parser.add_argument("--segments", type=int, default=60)
    parser.add_argument("--true-d", action="store_true")
    parser.add_argument("--network", default="")
    args = parser.parse_args()
    settings = PlannerSettings(margin=args.margin, segments=args.segments)
    print(f"margin {settings.margin:.4f} m, {settings.segments} segments")
    print(HEADER)
    for task in NAVIGATION_TASKS + EXPLORATION_TASKS:
        print(_row(task.name, None, settings), flush=True)
    if args.true_d:
        for task in NAVIGATION_TASKS:
            print(_row(task.name, PaperDisturbanceModel(-1.0), settings), flush=True)
    if args.network:
        hidden = [int(v) for v in args.network.split(",")]
        print(_row("task1", _random_network(hidden), settings), flush=True)


if __name__ == "__main__":
    main()
