"""Plans cached on disk, keyed by a hash of everything that determines them.

Key: SHA-256 of the canonical JSON of {planner version, start and goal, the model's
fingerprint, every planner setting, the plant parameters, the obstacles, X and U}. Two
requests with equal inputs share a plan; changing any input (or bumping
``planner.PLANNER_VERSION``) gives a new key, so a stale plan is never returned.

Where plans live (decided here):

* ``COMMITTED_PLAN_DIR`` = ``decm_mj/data/plans/``: the nominal plans (learning "none")
  of task1-3 and the nine exploration tasks with the default ``body`` margin, and of
  task1-3 with the ``paper`` margin, committed with the package (regenerate with
  ``python -m decm_mj.planning.cache --rebuild-committed``). Read-only in normal use.
* the user cache, ``$DECM_MJ_CACHE_DIR/plans`` if that variable is set, else
  ``$XDG_CACHE_HOME/decm-mj/plans`` (default ``~/.cache/decm-mj/plans``): every other plan
  (learned models, other settings). New plans are written here.

Lookup searches the committed directory first, then the user cache. Each plan is a pair
``<label>-<key[:16]>.npz`` (the trajectory's knot arrays plus the summary as JSON, and the
full key) and ``.json`` (the same summary, human-readable).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from decm_mj.fileio import CACHE_ENV, PACKAGE_DATA_DIR
from decm_mj.fileio import user_cache_dir as _user_root
from decm_mj.params import (
    EXPLORATION_TASKS,
    NAVIGATION_TASKS,
    OBSTACLES,
    STATE_SET,
    Obstacle,
    QuadrotorParams,
    TaskSpec,
    get_task,
    input_set,
)
from decm_mj.planning.checks import FeasibilityReport
from decm_mj.planning.model import DisturbanceModel, as_model
from decm_mj.planning.planner import (
    PLANNER_VERSION,
    InputTightening,
    PlannerSettings,
    PlanResult,
    plan_trajectory,
)
from decm_mj.planning.trajectory import Trajectory

COMMITTED_PLAN_DIR = PACKAGE_DATA_DIR / "plans"
_PLAN_FORMAT = "decm-mj.plan.v1"


def user_cache_dir() -> Path:
    """The per-user plan cache directory (not created here): ``plans/`` in
    :func:`decm_mj.fileio.user_cache_dir`."""
    return _user_root("plans")


def _key_settings(settings: PlannerSettings) -> dict:
    """The settings as keyed: a zero state margin is left out, so the plans made before
    that setting existed (the committed ones) keep their keys; any other margin is keyed."""
    data = settings.to_dict()
    if data["state_margin"] == 0.0:
        del data["state_margin"]
    return data


def plan_key(start, goal, model: DisturbanceModel | None, settings: PlannerSettings,
             params: QuadrotorParams | None = None,
             obstacles: Sequence[Obstacle] = OBSTACLES) -> str:
    """SHA-256 hex digest of the planner's inputs (see the module docstring)."""
    p = params or QuadrotorParams()
    payload = {
        "planner_version": PLANNER_VERSION,
        "start": [float(v) for v in start],
        "goal": [float(v) for v in goal],
        "model": as_model(model).fingerprint(),
        "settings": _key_settings(settings),
        "params": asdict(p),
        "obstacles": [[o.name, o.center_x, o.center_z, o.radius] for o in obstacles],
        "state_set": [list(STATE_SET.lower), list(STATE_SET.upper)],
        "input_set": [list(input_set(p).lower), list(input_set(p).upper)],
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


# ------------------------------------------------------------------ serialization
def _settings_from_dict(data: dict) -> PlannerSettings:
    kw = dict(data)
    kw["tightening"] = InputTightening(**kw["tightening"])
    kw["obstacle_fractions"] = tuple(kw["obstacle_fractions"])
    if kw.get("guess_waypoint") is not None:
        kw["guess_waypoint"] = tuple(kw["guess_waypoint"])
    return PlannerSettings(**kw)


def save_plan(path: str | os.PathLike, result: PlanResult, key: str = "") -> Path:
    """Write a plan (knot arrays + summary) to ``path`` (.npz) and its ``.json`` sidecar."""
    path = Path(path)
    summary = result.summary()
    summary["key"] = key
    text = json.dumps(summary, indent=1, sort_keys=True)
    result.trajectory.save(path, plan_format=np.array(_PLAN_FORMAT), summary=np.array(text),
                           key=np.array(key))
    path.with_suffix(".json").write_text(text + "\n")
    return path


def load_plan(path: str | os.PathLike) -> tuple[PlanResult, str]:
    """Read a plan written by :func:`save_plan`: the result and its key."""
    path = Path(path)
    traj = Trajectory.load(path)
    with np.load(path, allow_pickle=False) as z:
        if "plan_format" not in z.files or str(z["plan_format"]) != _PLAN_FORMAT:
            raise ValueError(f"{path}: not a plan file (expected format {_PLAN_FORMAT!r})")
        summary = json.loads(str(z["summary"]))
        key = str(z["key"])
    result = PlanResult(
        trajectory=traj,
        cost_J=summary["cost_J"],
        solver_cost_J=summary["solver_cost_J"],
        arrival_time_s=summary["arrival_time_s"],
        status=summary["status"],
        iterations=summary["iterations"],
        solve_time_s=summary["solve_time_s"],
        build_time_s=summary["build_time_s"],
        margin_m=summary["margin_m"],
        settings=_settings_from_dict(summary["settings"]),
        model=summary["model"],
        start=tuple(summary["start"]),
        goal=tuple(summary["goal"]),
        feasibility=FeasibilityReport.from_dict(summary["feasibility"]),
    )
    return result, key


# -------------------------------------------------------------------------- cache
@dataclass(frozen=True)
class PlanCache:
    """Search ``read_dirs`` in order for a key; write new plans into ``write_dir``."""

    read_dirs: tuple[Path, ...]
    write_dir: Path

    def find(self, key: str) -> Path | None:
        """The file holding ``key`` (full key checked), or None."""
        for d in self.read_dirs:
            for path in sorted(Path(d).glob(f"*-{key[:16]}.npz")):
                with np.load(path, allow_pickle=False) as z:
                    if "key" in z.files and str(z["key"]) == key:
                        return path
        return None

    def get(self, key: str) -> PlanResult | None:
        path = self.find(key)
        return None if path is None else load_plan(path)[0]

    def put(self, key: str, result: PlanResult, label: str = "plan") -> Path:
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in label)
        return save_plan(Path(self.write_dir) / f"{safe}-{key[:16]}.npz", result, key)


def default_cache() -> PlanCache:
    """Committed plans first, then the user cache (which receives new plans)."""
    user = user_cache_dir()
    return PlanCache((COMMITTED_PLAN_DIR, user), user)


def for_task(settings: PlannerSettings, task: TaskSpec) -> PlannerSettings:
    """``settings`` with the task's horizon bounds (s) and guess waypoint (m) where they
    differ from them (a built-in task's are the defaults: its settings, and so its plan's
    key, stay as they are)."""
    from dataclasses import replace

    own = {"t_min": float(task.horizon[0]), "t_max": float(task.horizon[1]),
           "guess_waypoint": None if task.guess_waypoint is None
           else tuple(float(v) for v in task.guess_waypoint)}
    changed = {k: v for k, v in own.items() if getattr(settings, k) != v}
    return replace(settings, **changed) if changed else settings


def cached_plan(task: TaskSpec | str, model: DisturbanceModel | None = None,
                settings: PlannerSettings | None = None,
                params: QuadrotorParams | None = None, *, cache: PlanCache | None = None,
                label: str | None = None,
                interrupted: Callable[[], bool] | None = None) -> tuple[PlanResult, str, bool]:
    """The plan of ``task`` from the cache, planning (and storing) it on a miss.

    Returns (result, key, hit). ``label`` names the file (default ``<task>-<model>``). The
    task's obstacles are part of the key (a task file's own obstacle field is planned around
    and cached by its content). ``interrupted``: passed to
    :func:`~decm_mj.planning.planner.plan_trajectory` (Ctrl-C stops a plan at once).
    """
    spec = get_task(task) if isinstance(task, str) else task
    s = settings or PlannerSettings()
    store = cache or default_cache()
    key = plan_key(spec.planned_start, spec.target, model, s, params, spec.obstacles)
    hit = store.get(key)
    if hit is not None:
        return hit, key, True
    result = plan_trajectory(spec.planned_start, spec.target, model, s, params, spec.obstacles,
                             interrupted=interrupted)
    store.put(key, result, label or f"{spec.name}-{as_model(model).fingerprint()}")
    return result, key, False


#: The committed plans: (task, margin name) pairs, all with learning "none".
COMMITTED_PLANS: tuple[tuple[str, str], ...] = (
    *((t.name, "body") for t in NAVIGATION_TASKS + EXPLORATION_TASKS),
    *((t.name, "paper") for t in NAVIGATION_TASKS),
)


def committed_cache(directory: Path = COMMITTED_PLAN_DIR) -> PlanCache:
    return PlanCache((Path(directory),), Path(directory))


def build_committed_plans(directory: Path = COMMITTED_PLAN_DIR) -> list[tuple[str, str,
                                                                               PlanResult]]:
    """(Re)plan every entry of ``COMMITTED_PLANS`` into ``directory``, removing the files
    there that no committed key uses. Returns (task, margin, result) per entry."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    store = committed_cache(directory)
    out, keep = [], set()
    for task, margin in COMMITTED_PLANS:
        s = PlannerSettings(margin=margin)
        spec = get_task(task)
        key = plan_key(spec.planned_start, spec.target, None, s)
        result = store.get(key)
        if result is None:
            result = plan_trajectory(spec.planned_start, spec.target, None, s)
            store.put(key, result, f"{task}-none-{margin}")
        keep.add(key[:16])
        out.append((task, margin, result))
    for path in directory.glob("*.npz"):
        if path.stem.rsplit("-", 1)[-1] not in keep:
            path.unlink()
            path.with_suffix(".json").unlink(missing_ok=True)
    return out


__all__ = [
    "CACHE_ENV", "COMMITTED_PLANS", "COMMITTED_PLAN_DIR", "PlanCache", "build_committed_plans",
    "cached_plan", "committed_cache", "default_cache", "for_task", "load_plan", "plan_key",
    "save_plan",
    "user_cache_dir",
]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="decm-mj plan cache maintenance")
    parser.add_argument("--rebuild-committed", action="store_true",
                        help="developer only: replan the committed nominal plans into "
                        "decm_mj/data/plans (the package's own files)")
    args = parser.parse_args(argv)
    if not args.rebuild_committed:
        parser.print_help()
        return 0
    rows = build_committed_plans()
    print(f"{'task':10s} {'margin':6s} {'cost_J':>8s} {'T_a [s]':>8s} {'solve [s]':>9s}")
    for task, margin, r in rows:
        print(f"{task:10s} {margin:6s} {r.cost_J:8.2f} {r.arrival_time_s:8.3f} "
              f"{r.solve_time_s:9.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
