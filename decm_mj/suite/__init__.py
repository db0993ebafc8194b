"""dm_control-style task suite of the planar quadrotor (docs/run-contract.md).

    from decm_mj import suite          # or: import tasks (the top-level entry point)
    env = suite.load("task1")                      # a dm_control.rl.control.Environment
    env = suite.load("explore3", control_dt=2e-3, disturbance_sign=+1.0, random=0)

Tasks: ``task1..3`` (tag "navigation") and ``explore1..9`` (tag "exploration"), see
``decm_mj.params``. The only package that imports dm_control, on first use of a name below
(:mod:`decm_mj.suite.registration`, the Gymnasium ids, loads nothing). Details (observations,
reward, stepping and callback design): :mod:`decm_mj.suite.quad2d`. Nothing here renders; on
Linux without a display dm_control is imported without an OpenGL backend
(:mod:`decm_mj.suite.headless`; set ``MUJOCO_GL=egl`` to render).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dm_control.rl import control

#: The names computed from the suite's container (:data:`decm_mj.suite.quad2d.SUITE`).
_FROM_SUITE = ("SUITE", "ALL_TASKS", "NAVIGATION_TASKS", "EXPLORATION_TASKS", "TAGS")


def __getattr__(name: str):
    if name in _FROM_SUITE:
        suite = importlib.import_module("decm_mj.suite.quad2d").SUITE
        return {"SUITE": suite, "ALL_TASKS": tuple(suite),
                "NAVIGATION_TASKS": tuple(suite.tagged("navigation")),
                "EXPLORATION_TASKS": tuple(suite.tagged("exploration")),
                "TAGS": tuple(suite.tags())}[name]
    if name == "StraightLineReference":
        from decm_mj.suite.reference import StraightLineReference

        return StraightLineReference
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load(task_name: str, **kwargs) -> control.Environment:
    """The environment of ``task_name`` (a built-in task, the path of a TOML task file, or a
    task plugin: an entry point's name or ``module:attribute``); keyword arguments go to
    :func:`decm_mj.suite.quad2d.make_environment`. ValueError listing the valid names otherwise."""
    from decm_mj.suite import quad2d

    if task_name in quad2d.SUITE:
        return quad2d.SUITE[task_name](**kwargs)
    from decm_mj.task_files import resolve_task

    try:
        spec, _ = resolve_task(task_name)
    except ValueError as exc:
        raise ValueError(f"unknown task {task_name!r} ({exc}); valid tasks: "
                         f"{', '.join(quad2d.SUITE)}, a task file's path or a task plugin"
                         ) from None
    return quad2d.make_environment(spec, **kwargs)


__all__ = ["ALL_TASKS", "EXPLORATION_TASKS", "NAVIGATION_TASKS", "SUITE", "TAGS",
           "StraightLineReference", "load"]
