"""Task files: a navigation task in TOML, for flying one's own obstacle field.

The format (every key, its unit and default, and what is checked) is documented in
docs/plugins.md, *The task-file format*; ``examples/task_files/four_posts.toml`` is one.
:func:`load_task_file` checks the geometry before anything is planned or flown and raises
:class:`TaskFileError` (a ``ValueError``) naming the file and the problem;
:func:`resolve_task` turns a ``--task`` value (a built-in, a file, a plugin) into a TaskSpec.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from decm_mj.params import (
    ALL_TASKS,
    DEFAULT_ARENA_BOX,
    DEFAULT_HORIZON,
    MAX_OBSTACLES,
    VEHICLE,
    Obstacle,
    TaskSpec,
)
from decm_mj.plugins import PluginError, PluginSource, Registry

_KEYS = {"name", "vehicle_start", "plan_start", "goal", "horizon", "guess_waypoint", "arena",
         "state_box", "obstacles"}
_DEFAULT_BOX = {"x": [0.0, 15.0], "z": [0.0, 15.0]}
_DEFAULT_ARENA = {"x": list(DEFAULT_ARENA_BOX[:2]), "z": list(DEFAULT_ARENA_BOX[2:])}
#: The largest magnitude of a position, radius or box bound in a task file (m): the built-in
#: navigation area is 15 m wide; the planner squares distances, so 1e300 would overflow.
MAX_COORDINATE_M = 1000.0
#: The largest horizon bound in a task file (s); the built-in tasks plan within 8-18 s.
MAX_HORIZON_S = 600.0


class TaskFileError(ValueError):
    """A task file that cannot be read or describes an impossible task."""


def _number(path: Path, key: str, value, bound: float = MAX_COORDINATE_M,
            unit: str = "m") -> float:
    """A finite number of magnitude <= bound (booleans are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TaskFileError(f"{path}: {key} must be a number, got {value!r}")
    if not (math.isfinite(value) and abs(value) <= bound):
        raise TaskFileError(f"{path}: {key} = {value!r} is not a finite number within "
                            f"+-{bound:g} {unit}")
    return float(value)


def _pair(path: Path, key: str, value, bound: float = MAX_COORDINATE_M,
          unit: str = "m") -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise TaskFileError(f"{path}: {key} must be two finite numbers, got {value!r}")
    return tuple(_number(path, f"{key}[{i}]", v, bound, unit) for i, v in enumerate(value))


def _range(path: Path, key: str, value, bound: float = MAX_COORDINATE_M,
           unit: str = "m") -> tuple[float, float]:
    lo, hi = _pair(path, key, value, bound, unit)
    if not lo < hi:
        raise TaskFileError(f"{path}: {key} = [{lo:g}, {hi:g}] must have lower < upper")
    return lo, hi


def _box(path: Path, key: str, table) -> tuple[tuple[float, float], tuple[float, float]]:
    if not isinstance(table, dict) or set(table) != {"x", "z"}:
        raise TaskFileError(f"{path}: {key} must be a table with x = [lo, hi] and z = [lo, hi], "
                            f"got {table!r}")
    return _range(path, f"{key}.x", table["x"]), _range(path, f"{key}.z", table["z"])


def _obstacles(path: Path, entries) -> tuple[Obstacle, ...]:
    if not isinstance(entries, list) or not entries:
        raise TaskFileError(f"{path}: obstacles must be a non-empty list of [[obstacles]] "
                            "tables (name, center, radius)")
    if len(entries) > MAX_OBSTACLES:
        raise TaskFileError(f"{path}: {len(entries)} obstacles, more than the planner's "
                            f"limit of {MAX_OBSTACLES} (planning time and memory grow with "
                            "each: docs/planner.md, Limits)")
    obstacles, seen = [], set()
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict) or set(entry) != {"name", "center", "radius"}:
            raise TaskFileError(f"{path}: obstacle {i + 1} must have exactly name, center and "
                                f"radius, got {entry!r}")
        name = entry["name"]
        if not isinstance(name, str) or not name.isidentifier():
            raise TaskFileError(f"{path}: obstacle name {name!r} must be an identifier "
                                "(letters, digits, underscores)")
        if name in seen:
            raise TaskFileError(f"{path}: duplicate obstacle name {name!r}")
        seen.add(name)
        cx, cz = _pair(path, f"obstacle {name!r} center", entry["center"])
        radius = _number(path, f"obstacle {name!r} radius", entry["radius"])
        if not radius > 0:
            raise TaskFileError(f"{path}: obstacle {name!r} radius must be > 0, got "
                                f"{entry['radius']!r}")
        obstacles.append(Obstacle(name, cx, cz, radius))
    return tuple(obstacles)


def _check_point(path: Path, what: str, point, obstacles, box, arena, reach: float) -> None:
    (x0, x1), (z0, z1) = box
    if not (x0 <= point[0] <= x1 and z0 <= point[1] <= z1):
        raise TaskFileError(f"{path}: {what} {list(point)} is outside the state box "
                            f"[{x0:g}, {x1:g}] x [{z0:g}, {z1:g}] m")
    if not (arena[0] <= point[0] <= arena[1] and arena[2] <= point[1] <= arena[3]):
        raise TaskFileError(f"{path}: {what} {list(point)} is outside the arena")
    for o in obstacles:
        gap = math.hypot(point[0] - o.center_x, point[1] - o.center_z) - o.radius
        if gap <= reach:
            raise TaskFileError(f"{path}: {what} {list(point)} is inside obstacle {o.name!r} "
                                f"(clearance {gap:.3g} m, the vehicle needs more than "
                                f"{reach:.3g} m)")


def load_task_file(path: str | Path) -> TaskSpec:
    """Read and check a TOML task file; the :class:`TaskSpec` it describes (tag ``file``)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise TaskFileError(f"task file {path} does not exist") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise TaskFileError(f"task file {path} cannot be read: {exc}") from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise TaskFileError(f"{path}: unknown keys {unknown}; valid: {sorted(_KEYS)}")
    for key in ("vehicle_start", "goal", "obstacles"):
        if key not in data:
            raise TaskFileError(f"{path}: missing {key!r}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise TaskFileError(f"{path}: name must be a non-empty string, got {name!r}")
    vehicle_start = _pair(path, "vehicle_start", data["vehicle_start"])
    plan_start = _pair(path, "plan_start", data.get("plan_start", vehicle_start))
    goal = _pair(path, "goal", data["goal"])
    horizon = _range(path, "horizon", data.get("horizon", list(DEFAULT_HORIZON)),
                     MAX_HORIZON_S, "s")
    if horizon[0] <= 0:
        raise TaskFileError(f"{path}: horizon must be positive, got {list(horizon)}")
    box = _box(path, "state_box", data.get("state_box", _DEFAULT_BOX))
    arena_box = _box(path, "arena", data.get("arena", _DEFAULT_ARENA))
    arena = (*arena_box[0], *arena_box[1])
    obstacles = _obstacles(path, data["obstacles"])
    reach = VEHICLE.circumradius
    for what, point in (("vehicle_start", vehicle_start), ("plan_start", plan_start),
                        ("goal", goal)):
        _check_point(path, what, point, obstacles, box, arena, reach)
    guess = data.get("guess_waypoint")
    if guess is not None:
        guess = _pair(path, "guess_waypoint", guess)
        _check_point(path, "guess_waypoint", guess, obstacles, box, arena, 0.0)
    return TaskSpec(name, plan_start, goal, vehicle_start, ("file",), obstacles, arena, box,
                    horizon, guess, str(path.resolve()))


#: Tasks by name: the built-ins (resolved by :func:`resolve_task` without importing anything),
#: the installed ``decm_mj.tasks`` entry points and ``module:attribute`` strings.
TASKS = Registry("task", {name: f"decm_mj.params:ALL_TASKS.{name}" for name in ALL_TASKS})


def _is_task_path(name: str) -> bool:
    return name.endswith(".toml") or "/" in name or "\\" in name


def resolve_task(name: str) -> tuple[TaskSpec, PluginSource | None]:
    """The task a ``--task`` value names, and its plugin source (None for a built-in or a
    task file, whose content is its identity).

    A built-in name, the path of a TOML task file, an installed ``decm_mj.tasks`` entry point
    or a ``module:attribute`` whose value is a TaskSpec, a task file's path or a function
    returning either. Raises TaskFileError or PluginError (both ValueErrors).
    """
    if not isinstance(name, str) or not name:
        raise PluginError(f"task must be a name or a path, got {name!r}")
    if name in ALL_TASKS:
        return ALL_TASKS[name], None
    if _is_task_path(name):
        return load_task_file(name), None
    obj, source = TASKS.resolve(name)
    if callable(obj) and not isinstance(obj, TaskSpec):
        try:
            obj = obj()
        except Exception as exc:
            raise PluginError(f"task {name!r} failed: {type(exc).__name__}: {exc}") from exc
    if isinstance(obj, (str, Path)):
        return load_task_file(obj), source
    if not isinstance(obj, TaskSpec):
        raise PluginError(f"task {name!r} is {obj!r}, not a TaskSpec or a task file's path")
    if len(obj.obstacles) > MAX_OBSTACLES:
        raise PluginError(f"task {name!r} has {len(obj.obstacles)} obstacles, more than the "
                          f"planner's limit of {MAX_OBSTACLES} (docs/planner.md, Limits)")
    return obj, source


__all__ = ["MAX_COORDINATE_M", "MAX_HORIZON_S", "TASKS", "TaskFileError", "load_task_file",
           "resolve_task"]
