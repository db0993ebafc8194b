"""Replay a flight's measured states through a fresh controller's compiled control step.

    python benchmarks/_replay.py STATES.npy OUT.npz [--reps 3]

Used by bench_batch.py (section ``step``), also in a subprocess on an older checkout (its
PYTHONPATH) for a before/after comparison: it uses only interfaces that predate the batched
loop (``control_step_kernel``; the controller from ``flight_context`` on an old checkout,
from ``resolve`` and ``set_up`` on this one). The control step's results depend only
on its inputs, so replaying the states a flight measured repeats that flight's
computations: the commands are bitwise the flight's, and the time per sample is the control
step's own. Writes the commands (K, 2), the Newton steps and the time (us) of every sample.
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from decm_mj.controllers.step_kernel import control_step_kernel, monotonic_ns
from decm_mj.experiments.settings import RunSettings
from decm_mj.geodesic import kernels as gk

#: The flight whose states are replayed (bench_batch.py records them with these settings).
SETTINGS = {"task": "task1", "law": "cancel", "start_noise": 0.5, "seed": 5}


@numba.njit(cache=False)  # compiled against the decm_mj on the path (no stale cache)
def _replay(X, T_x, T_u, T_xdot, T_dref, zeros2, coef, factor, work, out, istate, est, fbuf,
            ibuf, pbuf, U, us, steps):
    u = np.empty(2)
    d_out = np.empty(2)
    for k in range(X.shape[0]):
        tic = monotonic_ns()
        control_step_kernel(X[k], T_x[k], T_u[k], T_xdot[k], zeros2, T_dref[k], k, coef,
                            factor, work, out, istate, est, fbuf, ibuf, u, d_out, pbuf)
        us[k] = (monotonic_ns() - tic) * 1e-3
        U[k, 0] = u[0]
        U[k, 1] = u[1]
        steps[k] = istate[gk.IST_ITERATIONS]
    return 0


def _controller(settings: RunSettings):
    """(a fresh controller of the flight, its reference's start time t0 in s)."""
    try:
        from decm_mj.experiments.flight import flight_context  # the code before resolve
    except ImportError:
        from decm_mj.experiments.flight import set_up
        from decm_mj.experiments.resolve import resolve

        setup = set_up(resolve(settings), None, warm=False)
        return setup.controller, setup.t0
    _, declared, context, _ = flight_context(settings)
    return declared.build(context), float(context.reference.t0)


def replay(X: np.ndarray, reps: int = 3, control_dt: float = 2e-4):
    """(wall s per sample of the fastest of ``reps`` replays, U (K, 2), us (K,), steps (K,))."""
    c, t0 = _controller(RunSettings(**SETTINGS, duration=1.0))
    best = None
    for _ in range(reps):
        c.reset(t0, X[0].copy(), control_dt)
        n = len(X)
        t = c._t0 + np.arange(n) * control_dt
        x_ref, u_ref = c.reference.sample(t)
        tables = [np.ascontiguousarray(a, dtype=float) for a in (x_ref, u_ref)]
        xdot = np.ascontiguousarray(c.reference.sample_xdot(t), dtype=float)
        d_ref = np.zeros((n, 2))
        for a in (*tables, d_ref):
            a.setflags(write=False)
        sv = c.solver
        U, us, steps = np.zeros((n, 2)), np.zeros(n), np.zeros(n, dtype=np.int64)
        tic = time.perf_counter()
        _replay(X, tables[0], tables[1], xdot, d_ref, c._zeros2, sv.coef, sv.factor, sv.work,
                sv.out, sv.istate, c._step_state[5], c._step.fbuf, c._step.ibuf, c._pbuf, U,
                us, steps)
        wall = (time.perf_counter() - tic) / n
        if best is None or wall < best[0]:
            best = (wall, U, us, steps)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("states")
    parser.add_argument("out")
    parser.add_argument("--reps", type=int, default=3)
    args = parser.parse_args()
    wall, U, us, steps = replay(np.load(args.states), args.reps)
    np.savez(args.out, wall=wall, U=U, us=us, steps=steps)


if __name__ == "__main__":
    main()
