"""Speed of the simulation loop (prints a table; not a test).

Rows (microseconds per physics step, steps per second, real-time factor at sim_dt = 0.2 ms):

* bare ``mj_step`` (no callback),
* ``mj_step`` with a trivial Python callback,
* ``mj_step`` with the PropellerCallback (ctrl + paper disturbance wrench),
* the PropellerCallback alone (its own overhead: state conversion, disturbance, writes),
* ``decm_mj.simulate`` with a trivial controller (constant hover input), MuJoCo and ODE
  backends, control_dt = sim_dt,
* ``decm_mj.simulate`` with the LQR on the climb-and-turn reference.

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sim_loop.py [--steps N]``.
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from decm_mj.controllers.hover import LqrController
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.planning.reference import climb_and_turn_reference
from decm_mj.simulation import mjcf
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback
from decm_mj.simulation.loop import simulate
from decm_mj.simulation.state import write_state
from decm_mj.types import ControlOutput

SIM_DT = 2e-4


class ConstantHover:
    """A trivial controller: the hover input, no diagnostics."""

    name = "constant-hover"
    rate = float("nan")

    def __init__(self) -> None:
        self._out = ControlOutput(u=np.full(2, 0.5 * 0.486 * 9.81), x_ref=np.zeros(6),
                                  u_ref=np.zeros(2))

    def reset(self, t0, x0, control_dt):
        pass

    def command(self, t, x):
        return self._out


def best_of(fn, repeats: int = 3) -> tuple[float, float]:
    """Best (CPU time, wall time) in s of several repeats. The CPU time of this process is
    the robust number on a shared machine (wall time includes waiting for a core)."""
    cpu, wall = [], []
    for _ in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return min(cpu), min(wall)


def fresh(model):
    data = mujoco.MjData(model)
    write_state(data, np.array([4.0, 4.0, 0.1, 0.5, 0.2, 0.0]))
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    n = parser.parse_args().steps
    model = mjcf.compile_model(sim_dt=SIM_DT)
    rows: list[tuple[str, tuple[float, float]]] = []

    data = fresh(model)
    rows.append(("mj_step, no callback", best_of(
        lambda: [mujoco.mj_step(model, data) for _ in range(n)])))

    data = fresh(model)
    with installed_control_callback(lambda m, d: None):
        rows.append(("mj_step + trivial Python callback", best_of(
            lambda: [mujoco.mj_step(model, data) for _ in range(n)])))

    data = fresh(model)
    cb = PropellerCallback(model, data, PaperDisturbance(-1.0))
    cb.set_input(2.4, 2.4)
    with installed_control_callback(cb):
        rows.append(("mj_step + PropellerCallback (paper field)", best_of(
            lambda: [mujoco.mj_step(model, data) for _ in range(n)])))
    rows.append(("PropellerCallback alone (overhead)", best_of(
        lambda: [cb(model, data) for _ in range(n)])))

    duration = n * SIM_DT
    x0 = [4.0, 4.0, 0.0, 0.0, 0.0, 0.0]
    for backend in ("mujoco", "ode"):
        rows.append((f"simulate, trivial controller, {backend}", best_of(
            lambda b=backend: simulate(ConstantHover(), x0=x0, duration=duration,
                                       backend=b))))
    ref = climb_and_turn_reference()
    rows.append(("simulate, LQR on climb-and-turn, mujoco", best_of(
        lambda: simulate(LqrController(ref), ref, duration=duration))))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"sim_dt = {SIM_DT * 1e3:.1f} ms, {n} steps per row, best of 3, "
          f"load average {load:.1f} on {os.cpu_count()} cores")
    print(f"{'loop':<46} {'CPU us/step':>11} {'steps/s':>9} {'x real time':>11} "
          f"{'wall us/step':>12}")
    for name, (cpu, wall) in rows:
        cpu, wall = cpu / n, wall / n
        print(f"{name:<46} {cpu * 1e6:11.2f} {1 / cpu:9.0f} {SIM_DT / cpu:11.1f} "
              f"{wall * 1e6:12.2f}")


if __name__ == "__main__":
    main()
