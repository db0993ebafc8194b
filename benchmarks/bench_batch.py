"""The batched closed loop against today's process pool, bare mj_step and itself (tables).

    nice -n 10 .venv/bin/python benchmarks/bench_batch.py [--rounds 2] [--samples 22]
        [--duration S] [--batch-size 16] [--threads 1] [--sections campaign sweep memory]

Sections:

* ``campaign``: one campaign (tasks 1-3, ``--samples`` random starts each: --seed and
  --start-noise 0.5 m, DE-CCM with --law cancel, the planned duration unless
  ``--duration``) flown ``--rounds`` times through ``run_campaign`` on 2 local workers
  (record none) without batches and with them (``batch_size=--batch-size``,
  ``batch_threads=--threads``: each worker flies a batch at a time), interleaved pool /
  batch / pool / batch so the machine's load falls on both; bare ``mj_step`` (a Python
  loop on one MjData of the project's MJCF) measured between them. Prints flights per
  minute of each, their ratio, and the batched campaign's flight-steps per second per
  core (physics steps of the campaign / its wall time / the 2 workers) against bare
  mj_step's steps per second on one core.
* ``sweep``: the batched loop alone (its batches set up first, result assembly not timed):
  flight-steps per second, and per core against bare mj_step measured just before, for
  batch sizes and 1 or 2 threads (``--sweep-flights`` flights of task 1, DE-CCM cancel,
  ``--sweep-duration`` s).
* ``memory``: the batch's arrays per flight (bytes) for flights of the planned duration,
  and the process's resident memory growth per flight while a batch of them flies.
* ``step``: the control step: a 10 s flight's measured states replayed through a fresh
  controller's compiled step (benchmarks/_replay.py: its commands bitwise the flight's),
  time per sample by Newton steps; with ``--before DIR`` (an older checkout, e.g. ``git
  archive <commit> | tar -x -C DIR``) the same replay on that code in a subprocess, and
  whether its commands are bitwise these; and the parts: the gradient-only energy per node
  and in SIMD lanes, the 66 x 66 triangular solves (both, as ``cholesky_solve``; the
  decrement's forward substitution alone, what a converged sample runs; both with the
  Newton step), the Hessian with its factorization.

The machine may be shared: the load average is printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco

from decm_mj.experiments.batch_flights import fly_batch
from decm_mj.experiments.campaign import run_campaign
from decm_mj.experiments.campaign.spec import expand
from decm_mj.experiments.flight import set_up
from decm_mj.experiments.resolve import resolve
from decm_mj.experiments.settings import RunSettings
from decm_mj.simulation.mjcf import compile_model


def campaign_spec(samples: int, duration: float | None) -> dict:
    base = {"controller": "de-ccm", "law": "cancel", "learning": "none", "start_noise": 0.5}
    if duration is not None:
        base["duration"] = duration
    return {"name": "bench-batch", "base": base,
            "grid": {"task": ["task1", "task2", "task3"]},
            "random": {"samples": samples, "sampling_seed": 2026, "seed": [0, 999999]}}


def resolve_flight(settings: RunSettings):
    """The flight set up as ``fly`` sets it up (plan, controller, configuration), no warm-up."""
    return set_up(resolve(settings), None, warm=False)


def physics_steps(out: Path) -> int:
    """The physics steps of a campaign's flights (its results table)."""
    import pyarrow.parquet as pq

    return int(sum(pq.read_table(out / "results.parquet")["physics_steps"].to_pylist()))


def bare_mj_step(steps: int = 100_000) -> float:
    """mj_step per second on one core (a Python loop on one MjData, hovering)."""
    model = compile_model()
    data = mujoco.MjData(model)
    data.qpos[:2] = 1.0
    data.ctrl[:] = 2.384
    tic = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.perf_counter() - tic)


def _statuses(rows) -> str:
    names = sorted({r["status"] for r in rows})
    return ",".join(f"{s}={sum(r['status'] == s for r in rows)}" for s in names)


def section_campaign(args) -> None:
    spec = campaign_spec(args.samples, args.duration)
    n = len(expand(spec).flights)
    print(f"campaign: {n} flights (tasks 1-3 x {args.samples} random starts, DE-CCM cancel, "
          f"{'planned duration' if args.duration is None else f'{args.duration:g} s'}); "
          f"batch size {args.batch_size}, {args.threads} threads; load average "
          f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
    fly_batch([RunSettings(task="task1", duration=0.01)])  # compile / load the kernels
    header = (f"{'round':>5s} {'executor':10s} {'wall s':>7s} {'flights/min':>11s} "
              f"{'load':>5s} {'statuses':>14s}")
    print(header)
    print("-" * len(header))
    pool_fpm, batch_fpm, steps_per_s, mj = [], [], [], [bare_mj_step()]
    for r in range(args.rounds):
        for name in ("pool2", "batch"):
            with tempfile.TemporaryDirectory(prefix="bench-batch-") as tmp:
                tic = time.perf_counter()
                options = {} if name == "pool2" else {"batch_size": args.batch_size,
                                                       "batch_threads": args.threads}
                table = run_campaign(spec, tmp, jobs=2, record="none", progress=False,
                                     report=False, log=lambda *_: None, **options)
                rows = table.to_pylist()
                wall = time.perf_counter() - tic
                steps = physics_steps(Path(tmp))
            fpm = 60 * len(rows) / wall
            (pool_fpm if name == "pool2" else batch_fpm).append(fpm)
            if name == "batch":
                steps_per_s.append(steps / wall / 2)  # 2 workers
            print(f"{r + 1:5d} {name:10s} {wall:7.1f} {fpm:11.1f} {os.getloadavg()[0]:5.1f} "
                  f"{_statuses(rows):>14s}")
            mj.append(bare_mj_step())
    pool, batch = statistics.mean(pool_fpm), statistics.mean(batch_fpm)
    mj_rate = statistics.median(mj)
    per_core = statistics.mean(steps_per_s)
    print(f"mean flights/min: pool2 {pool:.1f}, batch {batch:.1f}: batch / pool2 = "
          f"{batch / pool:.2f}")
    print(f"bare mj_step: {mj_rate:,.0f} steps/s on one core (median of {len(mj)}); batched "
          f"campaign: {per_core:,.0f} flight-steps/s per core = {per_core / mj_rate:.3f} of "
          "bare mj_step")


def _loop_rate(resolved, size: int, threads: int) -> tuple[float, int]:
    """(wall s, physics steps) of the batched loop alone over ``resolved`` flights in
    batches of ``size`` on ``threads`` threads: the batches are set up first, only their
    physics-step loops are timed (no result assembly)."""
    from concurrent.futures import ThreadPoolExecutor

    import numba

    from decm_mj.simulation import batch_layout as lo
    from decm_mj.simulation.batch_arrays import BatchItem, _Flights
    from decm_mj.simulation.batch_loop import _Driver

    chunks = [resolved[i:i + size] for i in range(0, len(resolved), size)]
    batches = [_Flights([BatchItem(f.controller, f.config, f.options, f.x0, f.t0)
                         for f in chunk]) for chunk in chunks]
    def fly(fl) -> None:
        numba.set_num_threads(1)  # per thread: one compiled thread in each batch, as fly_batch
        _Driver(fl).run()

    tic = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(fly, batches))
    wall = time.perf_counter() - tic
    return wall, sum(int(fl.fl_i[f, lo.I_STEP]) for fl in batches for f in range(len(fl.items)))


def section_sweep(args) -> None:
    import numba

    numba.set_num_threads(1)
    flights = [RunSettings(task="task1", law="cancel", duration=args.sweep_duration,
                           start_noise=0.5, seed=i) for i in range(args.sweep_flights)]
    fly_batch(flights[:1])  # compile / load the kernels
    print(f"sweep: the batched loop alone (set-up and results not timed), "
          f"{args.sweep_flights} flights of {args.sweep_duration:g} s (task 1, DE-CCM cancel), "
          f"bare mj_step measured before each row; load average {os.getloadavg()[0]:.1f}")
    header = (f"{'batch size':>10s} {'threads':>7s} {'wall s':>7s} {'flight-steps/s':>15s} "
              f"{'per core':>9s} {'mj_step/s':>10s} {'per core / mj_step':>19s}")
    print(header)
    print("-" * len(header))
    for size in args.sweep_sizes:
        for threads in (1, 2):
            mj = bare_mj_step()
            resolved = [resolve_flight(s) for s in flights]  # fresh controllers each time
            wall, steps = _loop_rate(resolved, size, threads)
            rate = steps / wall
            print(f"{size:10d} {threads:7d} {wall:7.1f} {rate:15,.0f} {rate / threads:9,.0f} "
                  f"{mj:10,.0f} {rate / threads / mj:19.3f}")


def section_memory(args) -> None:
    from decm_mj.simulation import batch_loop
    from decm_mj.simulation.batch_arrays import BatchItem, _Flights

    n = 16
    flights = [resolve_flight(RunSettings(task="task1", law="cancel", start_noise=0.5,
                                          seed=i)) for i in range(n)]
    rss0 = _rss()
    fl = _Flights([BatchItem(f.controller, f.config, f.options, f.x0, f.t0) for f in flights])
    arrays = fl.buffers.nbytes / n
    batch_loop._Driver(fl).run()
    rss1 = _rss()
    duration = flights[0].config.duration
    print(f"memory: batch arrays {arrays / 1e6:.1f} MB per flight of {duration:.1f} s "
          f"({arrays / flights[0].config.n_control:.0f} B per control sample, allocated); "
          f"resident memory grew {(rss1 - rss0) / 1e6 / n:.1f} MB per flight flying a batch "
          f"of {n} (the pages written)")


def _rss() -> int:
    """The process's resident memory now (bytes; Linux /proc)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def section_step(args) -> None:
    import subprocess
    import sys

    import numba
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import _replay

    from decm_mj.simulation import batch_layout as lo
    from decm_mj.simulation.batch_arrays import BatchItem, _Flights
    from decm_mj.simulation.batch_loop import _Driver

    f = resolve_flight(RunSettings(**_replay.SETTINGS, duration=10.0))
    fl = _Flights([BatchItem(f.controller, f.config, f.options, f.x0, f.t0)])
    _Driver(fl).run()
    n = int(fl.fl_i[0, lo.I_N_MON])
    X = fl.s_x[0, :n].copy()
    logged = fl.l_uc[0, :int(fl.fl_i[0, lo.I_LOG_N])]
    print(f"control step: replay of a 10 s flight ({n} samples; task 1, DE-CCM cancel, seed 5); "
          f"load average {os.getloadavg()[0]:.1f}")
    trees = {"now": Path(__file__).resolve().parent.parent}
    if args.before:
        trees = {"before": Path(args.before).resolve(), **trees}
    runs = {name: [] for name in trees}
    with tempfile.TemporaryDirectory() as tmp:
        np.save(Path(tmp) / "X.npy", X)
        for _ in range(args.step_rounds):  # alternating fresh processes, the best of each
            for name, tree in trees.items():
                subprocess.run([sys.executable,
                                str(Path(__file__).resolve().parent / "_replay.py"),
                                str(Path(tmp) / "X.npy"), str(Path(tmp) / f"{name}.npz"),
                                "--reps", "2"], check=True, cwd=tree,
                               env={**os.environ, "PYTHONPATH": str(tree)})
                b = np.load(Path(tmp) / f"{name}.npz")
                runs[name].append((float(b["wall"]), b["U"], b["us"], b["steps"]))
    rows = [(name, *min(r, key=lambda v: v[0])) for name, r in runs.items()]
    U = rows[-1][2]
    print(f"  commands bitwise the flight's at its logged samples: "
          f"{U[::fl.L][:len(logged)].tobytes() == logged[:len(U[::fl.L])].tobytes()}")
    if args.before:
        print(f"  before's commands bitwise these: {rows[0][2].tobytes() == U.tobytes()}")
    header = (f"  {'code':7s} {'us/sample':>9s} {'median':>7s} {'0 steps':>8s} "
              f"{'1 step':>8s} {'2+ steps':>9s}   (best of {args.step_rounds}, alternating)")
    print(header)
    for name, w, _, t, st in rows:
        zero, one, rest = t[st == 0], t[st == 1], t[st > 1]
        print(f"  {name:7s} {w * 1e6:9.2f} {np.median(t):7.2f} {zero.mean():8.2f} "
              f"{one.mean() if one.size else float('nan'):8.2f} "
              f"{rest.mean() if rest.size else float('nan'):9.2f}   "
              f"(samples: {zero.size}, {one.size}, {rest.size})")
    _parts(f.controller, numba, np)


def _parts(controller, numba, np) -> None:
    """The parts of a solve, each in a compiled loop on one warm-started geodesic."""
    from decm_mj.geodesic import energy_kernels as ek
    from decm_mj.geodesic import energy_lanes as el
    from decm_mj.geodesic import kernels as gk
    from decm_mj.geodesic import linalg_kernels as lk

    @numba.njit
    def per_node(reps, kind, exps, sc, disc, mid, half, coef, grad, Hg, Hc, work):
        s = 0.0
        for _ in range(reps):
            s += ek.energy_and_derivatives(kind, exps, sc, disc, mid, half, coef, grad, False,
                                           Hg, Hc, work)
        return s

    @numba.njit
    def in_lanes(reps, kind, exps, sc, disc, mid, half, coef, grad, lanes):
        s = 0.0
        for _ in range(reps):
            s += el.energy_and_gradient_lanes(kind, exps, sc, disc, mid, half, coef, grad,
                                              lanes)
        return s

    @numba.njit
    def solves(reps, L, b, out):
        s = 0.0
        for _ in range(reps):
            lk.cholesky_solve(L, b, out)
            s += out[0]
        return s

    @numba.njit
    def decrement(reps, L, recip, g, y, step):
        s = 0.0
        for _ in range(reps):
            s += gk._decrement(L, recip, g, y)
            if step:
                gk._newton_step(L, recip, y)
        return s

    @numba.njit
    def factorize(reps, kind, exps, sc, disc, mid, half, coef, grad, Hg, Hc, work, F):
        n = F.shape[0]
        for _ in range(reps):
            ek.energy_and_derivatives(kind, exps, sc, disc, mid, half, coef, grad, True, Hg,
                                      Hc, work)
            for i in range(n):
                for j in range(i + 1):
                    F[i, j] = Hg[i, j] + Hc[i, j]
            lk.cholesky_inplace(F)
        return F[0, 0]

    sv = controller.solver
    kind, exps, sc, disc = sv.kernel_args
    x_star = np.array([2.0, 3.0, 0.0, 0.5, 0.0, 0.0])
    x = x_star + np.array([0.3, -0.2, 0.05, 0.2, -0.1, 0.3])
    sv.reset()
    sv.solve(x_star, x)
    m = sv.coef.shape[0]
    n = 6 * m
    coef, L = sv.coef.copy(), sv.factor.copy()
    mid, half = 0.5 * (x_star + x), 0.5 * (x - x_star)
    grad, Hg, Hc = np.zeros(n + 12), np.zeros((n, n)), np.zeros((n, n))
    work, lanes = np.zeros(sv.work.size), np.zeros(2 * n * n)
    geo = (kind, exps, sc, disc, mid, half, coef, grad)

    def best(fn, *args, reps=5000):
        fn(3, *args)
        times = []
        for _ in range(5):
            tic = time.perf_counter()
            fn(reps, *args)
            times.append((time.perf_counter() - tic) / reps * 1e6)
        return min(times)

    print(f"  parts (us, best of 5; {disc.shape[0]} nodes, degree {m + 1}):")
    print(f"    energy + gradient, per node     {best(per_node, *geo, Hg, Hc, work):8.2f}")
    print(f"    energy + gradient, in lanes     {best(in_lanes, *geo, lanes):8.2f}")
    recip = 1.0 / np.diag(L)
    print(f"    triangular solves 66 x 66       "
          f"{best(solves, L, np.ones(n), np.zeros(n), reps=20000):8.2f}   (cholesky_solve)")
    print(f"    decrement (forward only)        "
          f"{best(decrement, L, recip, np.ones(n), np.zeros(n), False, reps=20000):8.2f}"
          "   (what a converged sample solves)")
    print(f"    decrement + Newton step         "
          f"{best(decrement, L, recip, np.ones(n), np.zeros(n), True, reps=20000):8.2f}")
    print(f"    Hessian + factorization         "
          f"{best(factorize, *geo, Hg, Hc, work, np.zeros((n, n)), reps=300):8.2f}"
          "   (once per 500 solves or a failed step)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--samples", type=int, default=22, help="random starts per task")
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sweep-sizes", type=int, nargs="+", default=[8, 16, 32])
    parser.add_argument("--sweep-flights", type=int, default=32)
    parser.add_argument("--sweep-duration", type=float, default=3.0)
    parser.add_argument("--step-rounds", type=int, default=3)
    parser.add_argument("--before", default=None,
                        help="an older checkout for the control step's before/after (step)")
    parser.add_argument("--sections", nargs="+", default=["campaign", "sweep", "memory", "step"],
                        choices=("campaign", "sweep", "memory", "step"))
    args = parser.parse_args()
    for section in args.sections:
        globals()[f"section_{section}"](args)
        print()


if __name__ == "__main__":
    main()
