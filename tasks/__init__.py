"""dm_control-style task suite of the planar quadrotor (DESIGN.md section 3).

    import tasks
    env = tasks.load("task1")                      # a dm_control.rl.control.Environment
    env = tasks.load("explore3", control_dt=2e-3, disturbance_sign=+1.0, random=0)

Tasks: ``task1..3`` (tag "navigation") and ``explore1..9`` (tag "exploration"), see
``decm_mj.params``. The only package that imports dm_control. Details (observations, reward,
stepping and callback design): :mod:`tasks.quad2d`. Nothing here renders; on a headless
machine set ``MUJOCO_GL=egl`` before importing to silence dm_control's GLFW warning.
"""

from __future__ import annotations

from dm_control.rl import control

from . import quad2d
from .reference import StraightLineReference

SUITE = quad2d.SUITE
ALL_TASKS: tuple[str, ...] = tuple(SUITE)
NAVIGATION_TASKS: tuple[str, ...] = tuple(SUITE.tagged("navigation"))
EXPLORATION_TASKS: tuple[str, ...] = tuple(SUITE.tagged("exploration"))
TAGS: tuple[str, ...] = tuple(SUITE.tags())


def load(task_name: str, **kwargs) -> control.Environment:
    """The environment of ``task_name``; keyword arguments go to
    :func:`tasks.quad2d.make_environment`. ValueError listing the valid names otherwise."""
    if task_name not in SUITE:
        raise ValueError(f"unknown task {task_name!r}; valid tasks: {', '.join(ALL_TASKS)}")
    return SUITE[task_name](**kwargs)


__all__ = ["ALL_TASKS", "EXPLORATION_TASKS", "NAVIGATION_TASKS", "SUITE", "TAGS",
           "StraightLineReference", "load"]
