"""The planner's limits: at most MAX_OBSTACLES obstacles, a wall-time limit, and a plan that
Ctrl-C stops at once (it is computed in a forked child process that is killed)."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from decm_mj.params import MAX_OBSTACLES, Obstacle, get_task
from decm_mj.planning.isolation import POLL_S, TimeLimitExceeded, run_isolated
from decm_mj.planning.planner import (
    PlannerSettings,
    PlanningError,
    check_obstacle_count,
    plan_trajectory,
)

ROOT = Path(__file__).resolve().parent.parent


def far_obstacles(n: int, seed: int = 0) -> tuple[Obstacle, ...]:
    """n small obstacles beyond the state box (p_x > 16 m): the NLP has their constraints,
    the plan of task 1 does not touch them."""
    rng = np.random.default_rng(seed)
    return tuple(Obstacle(f"far{i}", float(rng.uniform(16.5, 40.0)),
                          float(rng.uniform(-20.0, 35.0)), 0.1) for i in range(n))


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_more_obstacles_than_the_limit_are_refused_before_planning():
    obstacles = far_obstacles(MAX_OBSTACLES + 1)
    tic = time.perf_counter()
    with pytest.raises(ValueError, match=f"{MAX_OBSTACLES + 1} obstacles, more than the "
                                         f"planner's limit of {MAX_OBSTACLES}"):
        plan_trajectory((2.0, 0.0), (8.0, 10.0), obstacles=obstacles)
    assert time.perf_counter() - tic < 1.0  # nothing was transcribed
    check_obstacle_count(obstacles, max_obstacles=MAX_OBSTACLES + 1)  # the limit can be raised


def test_the_isolated_plan_is_the_in_process_plan_bit_for_bit():
    spec = get_task("task1")
    here = plan_trajectory(spec.planned_start, spec.target, isolated=False)
    child = plan_trajectory(spec.planned_start, spec.target)
    np.testing.assert_array_equal(child.trajectory.x, here.trajectory.x)
    np.testing.assert_array_equal(child.trajectory.u, here.trajectory.u)
    assert child.cost_J == here.cost_J and child.iterations == here.iterations


def test_a_planning_error_crosses_the_process_boundary():
    err = PlanningError("Ipopt found no plan", "Infeasible_Problem_Detected", 12)
    err.add_note("details")
    back = pickle.loads(pickle.dumps(err))
    assert (str(back), back.status, back.iterations) == (str(err), err.status, 12)
    assert back.__notes__ == ["details"]


def test_run_isolated_returns_the_value_and_raises_the_childs_exception():
    assert run_isolated(lambda: {"pid": os.getpid(), "x": np.arange(3)},
                        time_limit_s=30)["pid"] != os.getpid()

    def fails():
        raise ValueError("bad input in the child")

    with pytest.raises(ValueError, match="bad input in the child") as info:
        run_isolated(fails, time_limit_s=30)
    assert any("planner's process" in n for n in info.value.__notes__)


def _sleeping_child(record: list):
    def fn():
        record.append(os.getpid())  # in the child: the parent's list is not changed
        time.sleep(60)
    return fn


def test_the_interrupt_flag_kills_the_child_at_once():
    started = time.monotonic()
    flag = {"set": False}

    def interrupted() -> bool:
        if time.monotonic() - started > 0.5:
            flag["set"] = True
        return flag["set"]

    tic = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_isolated(_sleeping_child([]), time_limit_s=60, interrupted=interrupted)
    assert time.monotonic() - tic < 0.5 + 10 * POLL_S + 1.0


def test_the_time_limit_kills_the_child():
    tic = time.monotonic()
    with pytest.raises(TimeLimitExceeded, match=r"time limit of 0\.3 s"):
        run_isolated(_sleeping_child([]), time_limit_s=0.3)
    assert time.monotonic() - tic < 2.0


def test_a_plan_over_its_time_limit_is_a_planning_error_naming_it():
    tic = time.monotonic()
    with pytest.raises(PlanningError, match=r"time limit of 0\.5 s") as info:
        plan_trajectory((2.0, 0.0), (8.0, 10.0), obstacles=far_obstacles(100),
                        time_limit_s=0.5)
    assert info.value.status == "Maximum_WallTime_Exceeded"
    assert time.monotonic() - tic < 3.0


def test_ipopts_own_time_limit_names_it_in_process():
    with pytest.raises(PlanningError, match="time limit") as info:
        plan_trajectory((2.0, 0.0), (8.0, 10.0), settings=PlannerSettings(),
                        obstacles=far_obstacles(60),
                        time_limit_s=0.01, isolated=False)
    assert info.value.status == "Maximum_WallTime_Exceeded"


_PLAN_1000 = """
import sys
import numpy as np
from decm_mj.params import Obstacle
from decm_mj.planning.planner import plan_trajectory
from decm_mj.simulation.interrupt import deferred_interrupts, interrupt_requested
rng = np.random.default_rng(0)
obstacles = [Obstacle(f"far{i}", float(rng.uniform(16.5, 40.0)), float(rng.uniform(-20.0, 35.0)),
                      0.1) for i in range(1000)]
print("planning", flush=True)
try:
    if sys.argv[1] == "deferred":  # as in `decm-mj run`: Ctrl-C only sets the flag
        with deferred_interrupts():
            plan_trajectory((2.0, 0.0), (8.0, 10.0), obstacles=obstacles, max_obstacles=1000,
                            interrupted=interrupt_requested)
    else:
        plan_trajectory((2.0, 0.0), (8.0, 10.0), obstacles=obstacles, max_obstacles=1000)
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(130)
"""


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["plain", "deferred"])
def test_ctrl_c_stops_a_plan_of_1000_obstacles_within_a_second(mode):
    """1,000 obstacles: casadi builds the NLP for about two minutes without returning to
    Python; SIGINT to the process group (what a terminal's Ctrl-C sends) raises
    KeyboardInterrupt within a second and the planner's process is gone."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _PLAN_1000, mode], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "planning"
        time.sleep(3.0)  # inside casadi's construction of the NLP
        children = [int(p) for p in subprocess.run(
            ["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()]
        assert children, "the plan runs in a child process"
        tic = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        line = proc.stdout.readline().strip()
        elapsed = time.monotonic() - tic
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert line == "interrupted" and proc.returncode == 130
    assert elapsed < 1.0, f"{elapsed:.2f} s"
    assert not any(_alive(c) for c in children)
