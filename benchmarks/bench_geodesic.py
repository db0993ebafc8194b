"""Geodesic solver: accuracy/speed study over (degree, nodes) and warm-started timing.

Usage (one core):
    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_geodesic.py
        [--metric auto|real|synthetic] [--pairs 300] [--duration 4] [--no-study]

Prints three tables:

1. accuracy study: for each (degree D, CGL nodes N), over random endpoint pairs in X
   (position offsets up to 2 m, cold starts) the worst and median relative errors of the
   energy and of the endpoint tangents gamma_s(0), gamma_s(1) against a degree-14,
   30-node Gauss-Legendre reference, and the cold solve time;
2. warm-started solves along a closed-loop-like sequence (x*, x moving smoothly, samples
   control_dt apart): median and p99 time per solve as a Python call, and the mean time
   per solve inside a compiled loop (the floor a numba control loop would see);
3. cold-start times at the default settings.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numba
import numpy as np

from decm_mj.ccm.metric import DEFAULT_METRIC_PATH, load_metric
from decm_mj.geodesic import kernels as gk
from decm_mj.geodesic.discretization import evaluate_curve
from decm_mj.geodesic.solver import DEFAULT_DEGREE, DEFAULT_NODES, DEFAULT_TOL, GeodesicSolver

ROOT = Path(__file__).resolve().parents[1]


def _test_helpers():
    """The synthetic metric, random pairs and closed-loop sequence of the unit tests."""
    spec = importlib.util.spec_from_file_location("test_geodesic",
                                                  ROOT / "tests" / "test_geodesic.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@numba.njit(cache=True)
def _compiled_sequence(args, x_star, x, tol, max_iter, max_age, line_check, coef, factor,
                       work, out, istate) -> int:
    """All solves of a sequence in one compiled loop; returns the number converged."""
    n_conv = 0
    for i in range(x.shape[0]):
        code = gk.solve_geodesic_kernel(args[0], args[1], args[2], args[3], x_star[i], x[i],
                                        tol, max_iter, max_age, line_check, coef, factor,
                                        work, out, istate)
        n_conv += code == gk.CODE_CONVERGED
    return n_conv


def accuracy_study(metric, helpers, n_pairs: int, configs) -> None:
    rng = np.random.default_rng(0)
    pairs = list(zip(*helpers.random_pairs(n_pairs, rng), strict=True))
    ref = helpers.high_order_reference(metric)
    line_refs = []
    for x_star, x in pairs:
        ref.reset()
        ok = ref.solve(x_star, x)
        line_refs.append((ok, ref.energy, ref.gamma_s0.copy(), ref.gamma_s1.copy()))
    print(f"\n## accuracy study: {n_pairs} cold pairs, reference degree "
          f"{helpers.REF_DEGREE} on {helpers.REF_NODES} Gauss-Legendre nodes, the lower of "
          f"its solves from the line and from the solver's curve")
    print("(g: first-variation tangents, the solver's output; poly g: the polynomial's own "
          "end derivatives; fail: unconverged solves, excluded)")
    print(f"{'D':>3} {'N':>3} | {'E max':>8} {'E med':>8} | {'g0 max':>8} {'g1 max':>8} "
          f"{'g med':>8} | {'poly g max':>10} | {'fail':>4} {'it med':>6} {'cold med us':>11} "
          f"{'cold p99 us':>11}")
    for D, N in configs:
        solver = GeodesicSolver(metric, degree=D, n_nodes=N)
        solver.solve(*pairs[0])  # compile / warm the cache
        eE, e0, e1, ep, its, ts, fails = [], [], [], [], [], [], 0
        for (x_star, x), line_ref in zip(pairs, line_refs, strict=True):
            solver.reset()
            t0 = time.perf_counter()
            conv = solver.solve(x_star, x)
            ts.append(time.perf_counter() - t0)
            if not conv:
                fails += 1
                continue
            ok, E_ref, g0, g1 = line_ref
            ref.warm_start(solver.coefficients())
            if ref.solve(x_star, x) and (not ok or ref.energy < E_ref):
                ok, E_ref, g0, g1 = True, ref.energy, ref.gamma_s0.copy(), ref.gamma_s1.copy()
            if not ok:
                continue
            eE.append(abs(solver.energy - E_ref) / E_ref)
            e0.append(np.linalg.norm(solver.gamma_s0 - g0) / np.linalg.norm(g0))
            e1.append(np.linalg.norm(solver.gamma_s1 - g1) / np.linalg.norm(g1))
            _, ends = evaluate_curve(solver.coefficients(), np.array([0.0, 1.0]))
            ep.append(max(np.linalg.norm(ends[0] - g0) / np.linalg.norm(g0),
                          np.linalg.norm(ends[1] - g1) / np.linalg.norm(g1)))
            its.append(solver.iterations)
        ts = np.array(ts) * 1e6
        print(f"{D:3d} {N:3d} | {max(eE):8.1e} {np.median(eE):8.1e} | {max(e0):8.1e} "
              f"{max(e1):8.1e} {np.median(e0 + e1):8.1e} | {max(ep):10.1e} | {fails:4d} "
              f"{np.median(its):6.0f} {np.median(ts):11.1f} {np.percentile(ts, 99):11.1f}")


def warm_sequence(metric, helpers, configs, duration: float, dts) -> None:
    print(f"\n## warm-started solves along a closed-loop-like sequence ({duration} s)")
    print("(per-call wall times of GeodesicSolver.solve from Python, and the same calls' "
          "thread CPU times (cpu p50/p99: without preemption by other processes); "
          "'compiled': mean wall and CPU time per solve of the sequence in one numba loop)")
    print(f"{'D':>3} {'N':>3} {'dt ms':>6} | {'median us':>9} {'p99 us':>7} {'mean us':>7} "
          f"{'max us':>7} | {'cpu p50':>7} {'cpu p99':>7} | {'compiled':>8} {'cpu':>6} | "
          f"{'it/solve':>8} {'fact/solve':>10} {'nonconv':>7}")
    for D, N in configs:
        for dt in dts:
            x_star, x = helpers.closed_loop_sequence(duration, dt)
            solver = GeodesicSolver(metric, degree=D, n_nodes=N)
            solver.solve(x_star[0], x[0])
            ts = np.empty(len(x))
            cs = np.empty(len(x))
            its = np.empty(len(x))
            facs = np.empty(len(x))
            conv = 0
            for i in range(len(x)):
                c0 = time.thread_time_ns()
                t0 = time.perf_counter()
                ok = solver.solve(x_star[i], x[i])
                ts[i] = time.perf_counter() - t0
                cs[i] = time.thread_time_ns() - c0
                conv += ok
                its[i] = solver.iterations
                facs[i] = solver.factorizations
            ts *= 1e6
            cs *= 1e-3
            solver.reset()
            state = (solver.coef, solver.factor, solver.work, solver.out, solver.istate)
            _compiled_sequence(solver.kernel_args, x_star[:2], x[:2], solver.tol,
                               solver.max_iter, solver.max_factor_age, False, *state)
            solver.reset()
            t0, c0 = time.perf_counter(), time.process_time()
            _compiled_sequence(solver.kernel_args, x_star, x, solver.tol, solver.max_iter,
                               solver.max_factor_age, False, *state)
            compiled = (time.perf_counter() - t0) / len(x) * 1e6
            cpu = (time.process_time() - c0) / len(x) * 1e6
            print(f"{D:3d} {N:3d} {dt * 1e3:6.1f} | {np.median(ts):9.1f} "
                  f"{np.percentile(ts, 99):7.1f} {ts.mean():7.1f} {ts.max():7.0f} | "
                  f"{np.median(cs):7.1f} {np.percentile(cs, 99):7.1f} | {compiled:8.1f} "
                  f"{cpu:6.1f} | {its.mean():8.2f} {facs.mean():10.4f} {len(x) - conv:7d}")


def cold_times(metric, helpers, n: int) -> None:
    rng = np.random.default_rng(1)
    solver = GeodesicSolver(metric)
    print(f"\n## cold starts at the defaults (D = {DEFAULT_DEGREE}, N = {DEFAULT_NODES}, "
          f"tol = {DEFAULT_TOL:g}), {n} random pairs")
    print(f"{'offset m':>8} | {'median us':>9} {'p99 us':>7} | {'it med':>6} {'it max':>6} "
          f"{'nonconv':>7}")
    for offset in (0.1, 0.5, 2.0):
        pairs = list(zip(*helpers.random_pairs(n, rng, max_offset=offset), strict=True))
        ts, its, fails = [], [], 0
        for x_star, x in pairs:
            solver.reset()
            t0 = time.perf_counter()
            ok = solver.solve(x_star, x)
            ts.append(time.perf_counter() - t0)
            its.append(solver.iterations)
            fails += not ok
        ts = np.array(ts) * 1e6
        print(f"{offset:8.1f} | {np.median(ts):9.1f} {np.percentile(ts, 99):7.1f} | "
              f"{np.median(its):6.0f} {max(its):6d} {fails:7d}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--metric", default="auto",
                   help="auto (the synthesized metric if present, else synthetic), real, "
                        "synthetic, or the path of a metric .npz")
    p.add_argument("--pairs", type=int, default=300)
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--no-study", action="store_true")
    p.add_argument("--warm", default=None,
                   help="comma-separated D/N settings for the warm-start table, e.g. 5/9,12/15")
    args = p.parse_args(argv)
    helpers = _test_helpers()
    if args.metric == "synthetic" or (args.metric == "auto"
                                       and not DEFAULT_METRIC_PATH.exists()):
        metric, name = helpers.rotating_metric(), "synthetic (tests' rotating_metric)"
    else:
        path = DEFAULT_METRIC_PATH if args.metric in ("auto", "real") else Path(args.metric)
        metric, name = load_metric(path), str(path)
    print(f"metric: {name} ({metric.feature_kind}, K = {metric.exponents.shape[0]} "
          f"features, condition number {metric.condition_number:.1f}), "
          f"numba threads {numba.get_num_threads()}")
    if not args.no_study:
        configs = [(2, 9), (3, 9), (5, 9), (6, 9), (8, 11), (10, 13), (11, 14), (12, 13),
                   (12, 15), (13, 16), (14, 17)]
        accuracy_study(metric, helpers, args.pairs, configs)
    warm_configs = [(2, 9), (5, 9), (8, 11), (10, 13), (DEFAULT_DEGREE, DEFAULT_NODES),
                    (14, 17)]
    if args.warm:
        warm_configs = [tuple(int(v) for v in c.split("/")) for c in args.warm.split(",")]
    warm_sequence(metric, helpers, list(dict.fromkeys(warm_configs)), args.duration,
                  (2e-4, 2e-3))
    cold_times(metric, helpers, 200)
    return 0


if __name__ == "__main__":
    sys.exit(main())
