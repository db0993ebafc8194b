"""Per-call cost of the disturbance estimator (one control sample), printed as a table.

Run: OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_estimator.py
Columns: median and p99 over batches of 25 calls. Rows: the class step computing f(x)
itself, the class step with f(x) given, the numba kernel called from Python, and the kernel
called inside a numba loop (per sample).
"""

from __future__ import annotations

import time

import numba
import numpy as np
from _timing import per_call_us

from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.estimation.estimator import (
    STATE_SIZE,
    DisturbanceEstimator,
    EstimatorSettings,
    estimator_kernel_reset,
    estimator_kernel_step,
    make_estimator_constants,
)

MODEL = PlanarQuadrotor()
X = np.array([5.0, 5.0, 0.1, 0.3, -0.2, 0.1])
U = MODEL.hover_input()
D_HAT = np.zeros(2)


@numba.njit(cache=False)
def _loop(state, consts, B, Bp, x, fx, u, d_hat, n):
    dc = np.empty(2)
    dr = np.empty(2)
    for _ in range(n):
        estimator_kernel_step(state, consts, B, Bp, x, fx, u, d_hat, dc, dr)
    return dc[0]


def main() -> None:
    rows = []
    for kf in (None, 30.0):
        settings = EstimatorSettings(filter_kf=kf)
        est = DisturbanceEstimator(settings, control_dt=0.0002)
        est.reset(X)
        est.step(X, None)
        fx = MODEL.f(X)
        rows.append((f"class step, f(x) computed (k_f={kf})",
                     *per_call_us(lambda est=est: est.step(X, U, D_HAT))))
        rows.append((f"class step, f(x) given (k_f={kf})",
                     *per_call_us(lambda est=est, fx=fx: est.step(X, U, D_HAT, fx))))
        state = np.zeros(STATE_SIZE)
        consts = make_estimator_constants(settings, 0.0002)
        B = np.ascontiguousarray(MODEL.B_const)
        Bp = np.linalg.pinv(B)
        estimator_kernel_reset(state, X)
        dc, dr = np.empty(2), np.empty(2)
        rows.append((f"kernel from Python (k_f={kf})", *per_call_us(
            lambda s=state, c=consts, B=B, Bp=Bp, fx=fx, dc=dc, dr=dr:
            estimator_kernel_step(s, c, B, Bp, X, fx, U, D_HAT, dc, dr))))
        _loop(state, consts, B, Bp, X, fx, U, D_HAT, 10)
        n = 1_000_000
        t0 = time.perf_counter()
        _loop(state, consts, B, Bp, X, fx, U, D_HAT, n)
        rows.append((f"kernel inside numba loop (k_f={kf})",
                     (time.perf_counter() - t0) / n * 1e6, float("nan")))
    print(f"{'variant':<44s} {'median us':>9s} {'p99 us':>9s}")
    for name, mean, p99 in rows:
        print(f"{name:<44s} {mean:9.3f} {p99:9.3f}")


if __name__ == "__main__":
    main()
