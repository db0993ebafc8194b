"""Cost of predictor feedback (``--predictor model``) in the control step (prints a table).

1. The prediction alone: :func:`decm_mj.controllers.predictor.predict_kernel` for delays of
   10, 30, 50 and 100 ms at the default 0.2 ms control period (RK4 steps of 1 ms, so 10 to
   100 steps of 4 drift evaluations), median time per call over repeated calls (us).
2. Whole flights, task 1, ``--law cancel``: the loop's timing of the full control step
   (geodesic + estimator + prediction + law + Python glue; median and p99, us) and the
   geodesic solve alone, without a predictor at 0 ms and with it at 10 / 30 / 50 ms.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_predictor.py [--no-flights]``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from decm_mj.controllers.predictor import (
    make_predictor_buffer,
    predict_kernel,
    samples_per_step,
)
from decm_mj.dynamics.model import PlanarQuadrotor

DT = 2e-4


def time_prediction(delay_ms: float, calls: int = 20000) -> float:
    """Median time (us) of one prediction over ``delay_ms`` (batches of 100 calls)."""
    model = PlanarQuadrotor()
    D = round(delay_ms * 1e-3 / DT)
    pbuf = make_predictor_buffer(D, DT, model.hover_input() * 1.01)
    x = np.array([1.0, 2.0, 0.1, 0.5, -0.2, 0.3])
    d = np.array([0.1, -0.1])
    B = np.ascontiguousarray(model.B_const)
    q = samples_per_step(DT)
    predict_kernel(x, d, B, 9.81, pbuf, 0, D, q)  # compile / load
    batches = []
    for _ in range(calls // 100):
        tic = time.perf_counter_ns()
        for _ in range(100):
            predict_kernel(x, d, B, 9.81, pbuf, 0, D, q)
        batches.append((time.perf_counter_ns() - tic) / 100 * 1e-3)
    return float(np.median(batches))


def fly(delay_ms: float, predictor: str) -> dict:
    from decm_mj.experiments.flight import run_flight
    from decm_mj.experiments.settings import RunSettings

    s = run_flight(RunSettings(task="task1", law="cancel", delay_ms=delay_ms,
                               predictor=predictor)).rollout.summary
    return s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-flights", action="store_true")
    args = parser.parse_args()
    print("prediction alone (0.2 ms control, 1 ms RK4 steps; python-call overhead included)")
    print(f"{'delay ms':>9} {'RK4 steps':>10} {'us/call':>9}")
    for ms in (10, 30, 50, 100):
        print(f"{ms:>9} {ms:>10} {time_prediction(ms):>9.2f}")
    if args.no_flights:
        return
    print("\ntask 1, --law cancel: control step (loop timing) and geodesic solve, us")
    print(f"{'delay ms':>9} {'predictor':>10} {'status':>18} {'step med':>9} {'step p99':>9} "
          f"{'geod med':>9}")
    for ms, pred in ((0, "none"), (10, "model"), (30, "model"), (50, "model")):
        s = fly(ms, pred)
        print(f"{ms:>9} {pred:>10} {s['status']:>18} {s['controller_median_us']:>9.1f} "
              f"{s['controller_p99_us']:>9.1f} {s['geodesic_median_us']:>9.1f}")


if __name__ == "__main__":
    main()
