"""The Gymnasium ids of the task suite, registered by ``import decm_mj`` (docs/gymnasium.md).

Each id names its environment class by an entry-point string (``module:Class``), which
Gymnasium imports only when the id is made: registering costs no MuJoCo, dm_control or numba
import. Gymnasium 1.x has no plugin discovery (its ``gymnasium.envs`` entry-point group was
removed in 1.0), so the ids exist once ``decm_mj`` is imported, or when the id names the
module: ``gymnasium.make("decm_mj:decm_mj/Task1-v1")``. Importing ``decm_mj`` does not import
Gymnasium either (:func:`register_when_imported`): if it is not imported yet, the ids are
registered right after it is, in whichever order the two are imported.

Versions: ``-v0`` (:class:`decm_mj.suite.gym_env.Quad2DEnv`: the dm_control suite's thrusts
in N, reward and unbounded observations) and ``-v1``
(:class:`decm_mj.suite.gym_env.ShapedQuad2DEnv`: actions in [-1, 1], a shaped reward, finite
observation bounds).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

from decm_mj.params import EXPLORATION_TASKS, NAVIGATION_TASKS

NAMESPACE = "decm_mj"
#: {version: the entry point of its environment class}.
ENTRY_POINTS = {0: "decm_mj.suite.gym_env:Quad2DEnv",
                1: "decm_mj.suite.gym_env:ShapedQuad2DEnv"}
#: The suite's task names, in the order of ``decm_mj.params``.
SUITE_TASKS = tuple(t.name for t in NAVIGATION_TASKS + EXPLORATION_TASKS)


def gym_id(task: str, version: int = 0) -> str:
    """The Gymnasium id of a suite task: ("task1", 0) -> "decm_mj/Task1-v0"."""
    if version not in ENTRY_POINTS:
        raise ValueError(f"unknown version {version!r}; valid: {sorted(ENTRY_POINTS)}")
    return f"{NAMESPACE}/{task[:1].upper()}{task[1:]}-v{version}"


def ids_of(version: int) -> dict[str, str]:
    """{Gymnasium id: suite task name} of one version, for every task of the suite."""
    return {gym_id(task, version): task for task in SUITE_TASKS}


#: The ``-v0`` ids: {id: task}.
GYM_IDS: dict[str, str] = ids_of(0)
#: The ``-v1`` ids: {id: task}.
GYM_IDS_V1: dict[str, str] = ids_of(1)


def register_environments() -> tuple[str, ...]:
    """Register every id of every version (idempotent); the ids (none without gymnasium)."""
    if importlib.util.find_spec("gymnasium") is None:
        return ()
    import gymnasium

    ids = []
    for version, entry_point in ENTRY_POINTS.items():
        for env_id, task in ids_of(version).items():
            if env_id not in gymnasium.registry:
                gymnasium.register(env_id, entry_point=entry_point, kwargs={"task": task})
            ids.append(env_id)
    return tuple(ids)


class _RegisterAfterImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when ``gymnasium`` is first imported, it takes the spec the other
    finders give and wraps its loader so that the ids are registered after the module ran;
    then it leaves ``sys.meta_path``."""

    def find_spec(self, fullname, path, target=None):
        if fullname != "gymnasium":
            return None
        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _RegisteringLoader(spec.loader)
        return spec


class _RegisteringLoader(importlib.abc.Loader):
    """A module loader that registers the ids after executing ``gymnasium``; everything else
    is the wrapped loader's."""

    def __init__(self, loader) -> None:
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        register_environments()

    def __getattr__(self, name: str):
        return getattr(self._loader, name)


def register_when_imported() -> None:
    """Register the ids now if Gymnasium is imported, else right after its import (nothing
    without Gymnasium); what ``import decm_mj`` calls."""
    if "gymnasium" in sys.modules:
        register_environments()
    elif importlib.util.find_spec("gymnasium") is not None and not any(
            isinstance(f, _RegisterAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())


__all__ = ["ENTRY_POINTS", "GYM_IDS", "GYM_IDS_V1", "NAMESPACE", "SUITE_TASKS", "gym_id",
           "ids_of", "register_environments", "register_when_imported"]
