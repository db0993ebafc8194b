"""The dm-control suite follows the flight verdicts: an episode ends with discount 0 on a
physical verdict (crashed, flipped, diverged) and otherwise at its time limit; dm_env's own
conformance tests run on every task."""

from __future__ import annotations

import math

import dm_env
import numpy as np
from absl.testing import absltest
from dm_env import test_utils

import tasks
from decm_mj.dynamics.disturbance import ConstantDisturbance
from decm_mj.params import (
    EXPLORATION_TASKS,
    NAVIGATION_TASKS,
    OBSTACLES,
    VEHICLE,
    QuadrotorParams,
)

HOVER = QuadrotorParams().hover_thrust
TASK_NAMES = tuple(t.name for t in NAVIGATION_TASKS + EXPLORATION_TASKS)


def test_an_open_loop_climb_in_free_space_lasts_its_time_limit():
    """1 s at 1.5x hover thrust from task 1's start (the paper's disturbance on): v_z passes
    3 m/s, far outside X (v_z <= 1) and past the withdrawn failure set (the episode used to
    end there after 0.63 s), in free space: 100 steps of 10 ms, all with discount 1."""
    env = tasks.load("task1", control_dt=0.01, time_limit=1.0)
    env.reset()
    steps = []
    ts = None
    while ts is None or not ts.last():
        ts = env.step(np.array([1.5 * HOVER, 1.5 * HOVER]))
        steps.append(ts)
    assert len(steps) == 100 and all(s.discount == 1.0 for s in steps)
    x = env.physics.state()
    assert x[4] > 4.0 and x[1] > 2.0
    assert env.task.status == "ok" and env.task.verdict is None


def test_a_flip_ends_the_episode_with_discount_zero_and_names_the_verdict():
    env = tasks.load("explore3")
    env.reset()
    x = env.physics.state()
    x[2] = 1.7  # |phi| > pi / 2
    env.physics.set_state(x)
    ts = env.step(np.array([HOVER, HOVER]))
    assert ts.step_type == dm_env.StepType.LAST and ts.discount == 0.0
    assert env.task.status == "flipped"
    env.reset()
    assert env.task.status == "ok"


def test_hitting_an_obstacle_ends_the_episode_as_a_crash():
    """Climb under obstacle 1 from (3.1, 4.0), level, 0.3 N above hover on each rotor and
    no disturbance: a constant acceleration a = 2 (0.3 N) / m, so the top of the collision
    box reaches the obstacle's lowest point, a distance d = z_c - r - h - 4.0 m above the
    start, at t = sqrt(2 d / a) (1.49 s); the crash is found at the end of that control
    sample, so within one control period after t."""
    obstacle = next(o for o in OBSTACLES if o.name == "obstacle1")
    d = obstacle.center_z - obstacle.radius - VEHICLE.half_height - 4.0
    t_contact = math.sqrt(2.0 * d / (2 * 0.3 / QuadrotorParams().mass))
    env = tasks.load("task1", control_dt=0.002, time_limit=3.0,
                     disturbance=ConstantDisturbance((0.0, 0.0)))
    env.reset()
    env.physics.set_state(np.array([3.1, 4.0, 0.0, 0.0, 0.0, 0.0]))
    n, ts = 0, None
    while ts is None or not ts.last():
        ts = env.step(np.array([HOVER + 0.3, HOVER + 0.3]))
        n += 1
    assert ts.discount == 0.0 and env.task.status == "crashed"
    assert env.task.verdict.crash["obstacle"] == "obstacle1"
    t_crash = env.task.verdict.crash["time_s"] - env.task.reference.t0
    assert t_contact - 1e-9 <= t_crash <= t_contact + 0.002 + 1e-9
    assert n < 3.0 / 0.002


def _conformance_case(task_name: str):
    class Conformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
        """dm_env's conformance tests; episodes of 5 steps (10 ms at 2 ms), hover thrust, so
        the action sequence runs through the end of two episodes."""

        def make_object_under_test(self):
            return tasks.load(task_name, control_dt=0.002, time_limit=0.01)

        def make_action_sequence(self):
            for _ in range(12):
                yield np.array([HOVER, HOVER])

    Conformance.__name__ = Conformance.__qualname__ = f"TestConformance_{task_name}"
    return Conformance


for _name in TASK_NAMES:
    globals()[f"TestConformance_{_name}"] = _conformance_case(_name)
del _name
