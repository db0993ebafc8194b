"""dm_control-style task suite of the planar quadrotor (docs/run-contract.md).

    from decm_mj import suite          # or: import tasks (the top-level entry point)
    env = suite.load("task1")                      # a dm_control.rl.control.Environment
    env = suite.load("explore3", control_dt=2e-3, disturbance_sign=+1.0, random=0)

Tasks: ``task1..3`` (tag "navigation") and ``explore1..9`` (tag "exploration"), see
``decm_mj.params``. The only package that imports dm_control. Details (observations, reward,
stepping and callback design): :mod:`decm_mj.suite.quad2d`. Nothing here renders; on a headless
machine set ``MUJOCO_GL=egl`` before importing to silence dm_control's GLFW warning.
"""

from __future__ import annotations

from dm_control.rl import control

from decm_mj.suite import quad2d
from decm_mj.suite.reference import StraightLineReference

SUITE = quad2d.SUITE
ALL_TASKS: tuple[str, ...] = tuple(SUITE)
NAVIGATION_TASKS: tuple[str, ...] = tuple(SUITE.tagged("navigation"))
EXPLORATION_TASKS: tuple[str, ...] = tuple(SUITE.tagged("exploration"))
TAGS: tuple[str, ...] = tuple(SUITE.tags())


def load(task_name: str, **kwargs) -> control.Environment:
    """The environment of ``task_name`` (a built-in task, the path of a TOML task file, or a
    task plugin: an entry point's name or ``module:attribute``); keyword arguments go to
    :func:`decm_mj.suite.quad2d.make_environment`. ValueError listing the valid names otherwise."""
    if task_name in SUITE:
        return SUITE[task_name](**kwargs)
    from decm_mj.task_files import resolve_task

    try:
        spec, _ = resolve_task(task_name)
    except ValueError as exc:
        raise ValueError(f"unknown task {task_name!r} ({exc}); valid tasks: "
                         f"{', '.join(ALL_TASKS)}, a task file's path or a task plugin"
                         ) from None
    return quad2d.make_environment(spec, **kwargs)


__all__ = ["ALL_TASKS", "EXPLORATION_TASKS", "NAVIGATION_TASKS", "SUITE", "TAGS",
           "StraightLineReference", "load"]
