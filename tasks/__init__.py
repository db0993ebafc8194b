"""The planar-quadrotor task suite as a top-level package: ``tasks.load("task1")``.

A thin entry point; the suite itself is :mod:`decm_mj.suite` (tasks, observations, reward,
stepping and the callback design: :mod:`decm_mj.suite.quad2d`). The same tasks as Gymnasium
environments (``decm_mj/Task1-v1`` ... for learning, ``-v0`` in the suite's units; 10 ms
actions; registered by ``import decm_mj``): :mod:`decm_mj.suite.gym_env`
(docs/gymnasium.md).
"""

from decm_mj.suite import (
    ALL_TASKS,
    EXPLORATION_TASKS,
    NAVIGATION_TASKS,
    SUITE,
    TAGS,
    StraightLineReference,
    load,
)

__all__ = ["ALL_TASKS", "EXPLORATION_TASKS", "NAVIGATION_TASKS", "SUITE", "TAGS",
           "StraightLineReference", "load"]
