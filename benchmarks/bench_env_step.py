"""Speed of the dm_control suite's env.step and of the Rerun recorder; prints two tables.

    MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_env_step.py

1. env.step per second (task1, paper disturbance, hover-ish actions) for an action every
   physics step (control_dt = sim_dt = 0.2 ms) and every 2 ms (10 substeps), next to the
   bare ``mj_step`` loop with the same propeller callback (``decm_mj.simulation.mujoco_plant``).
2. ``decm_mj.recording.write_recording`` for a 20 s run at log_dt = 2 ms (10,000 samples,
   geodesic of 9 nodes), with every scene sample and with the default scene_dt = 10 ms.
Timings are the best of ``--repeats`` runs (wall clock, one core).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # headless: silence GLFW before dm_control loads

import numpy as np

import tasks
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.params import QuadrotorParams
from decm_mj.recording import rrd as recording
from decm_mj.simulation.mjcf import compile_model
from decm_mj.simulation.mujoco_plant import MujocoPlant
from decm_mj.simulation.rollout import Rollout

HOVER = QuadrotorParams().hover_thrust


def _actions(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    return HOVER + rng.uniform(-0.2, 0.2, (n, 2))


def bench_env(control_dt: float, n_steps: int, repeats: int) -> float:
    """Best wall time per env.step, s."""
    actions = _actions(n_steps)
    best = np.inf
    for _ in range(repeats):
        env = tasks.load("task1", control_dt=control_dt)
        env.reset()
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        best = min(best, (time.perf_counter() - t0) / n_steps)
    return best


def bench_bare(n_steps: int, repeats: int) -> float:
    """Best wall time per physics step of the bare loop (set_input + mj_step + callback), s."""
    actions = _actions(n_steps)
    plant = MujocoPlant(compile_model(), PaperDisturbance(-1.0))
    best = np.inf
    for _ in range(repeats):
        plant.reset(0.0, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        with plant.activate():
            t0 = time.perf_counter()
            for a in actions:
                plant.set_input(a[0], a[1])
                plant.step()
            best = min(best, (time.perf_counter() - t0) / n_steps)
    return best


def synthetic_rollout(n: int = 10_000, nodes: int = 9, log_dt: float = 2e-3) -> Rollout:
    rng = np.random.default_rng(1)
    ro = Rollout.empty(n, nodes)
    ro.t[:] = log_dt * np.arange(n)
    s = np.linspace(0.0, 1.0, n)
    ro.x_ref[:, 0], ro.x_ref[:, 1] = 2.0 + 6.0 * s, 10.0 * s
    ro.x[:] = ro.x_ref + 0.01 * rng.standard_normal((n, 6))
    for name in ("u", "u_cmd", "u_ref", "d_true", "d_learned", "d_est"):
        getattr(ro, name)[:] = rng.uniform(0.0, 5.0, (n, 2))
    ro.energy[:] = 3.0 * np.exp(-1.6 * ro.t)
    ro.eeb[:] = 0.1
    w = np.linspace(0.0, 1.0, nodes)[None, :, None]
    ro.geodesic[:] = (1 - w) * ro.x_ref[:, None, :] + w * ro.x[:, None, :]
    return ro


def bench_recorder(repeats: int) -> list[tuple[str, float, int]]:
    ro = synthetic_rollout()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "recording.rrd"
        for label, scene_dt in (("every sample", None), ("scene_dt 10 ms", 0.01)):
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                recording.write_recording(path, ro, ro.x_ref, rate=0.8, alpha1=1 / 1.269,
                                          scene_dt=scene_dt)
                best = min(best, time.perf_counter() - t0)
            rows.append((label, best, path.stat().st_size))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="env steps per timing")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    bare = bench_bare(10 * args.steps, args.repeats)
    env_1 = bench_env(2e-4, args.steps, args.repeats)
    env_10 = bench_env(2e-3, args.steps // 5, args.repeats)
    print("| loop (task1, paper disturbance) | us per call | calls/s | physics steps/s |")
    print("|---|---:|---:|---:|")
    print(f"| bare mj_step + callback (1 physics step) | {bare * 1e6:.1f} | {1 / bare:,.0f} "
          f"| {1 / bare:,.0f} |")
    print(f"| env.step, control_dt 0.2 ms (1 substep) | {env_1 * 1e6:.1f} | {1 / env_1:,.0f} "
          f"| {1 / env_1:,.0f} |")
    print(f"| env.step, control_dt 2 ms (10 substeps) | {env_10 * 1e6:.1f} | "
          f"{1 / env_10:,.0f} | {10 / env_10:,.0f} |")
    print()
    print("| recorder, 20 s at log_dt 2 ms (10,000 samples, 9-node geodesic) | write s "
          "| file MB |")
    print("|---|---:|---:|")
    for label, seconds, size in bench_recorder(args.repeats):
        print(f"| {label} | {seconds:.3f} | {size / 1e6:.1f} |")


if __name__ == "__main__":
    main()
