"""The plans a store's flights need (and their references), made before the flights, on the
store's executor.

Each plan is cached by its own key (:func:`decm_mj.planning.cache.plan_key`: start, goal,
the planner's disturbance model, the planner settings), independent of a flight's address.
:func:`prepare_plans` takes each distinct :class:`~decm_mj.experiments.resolve.PlanRequest`
of the flights (equal when their identities are: task, learning, margin, state margin,
reference), looks it up in the cache in the driver and makes the missing ones as jobs on
the executor (:meth:`run`), one job per plan, so that parallel flights never plan the same
trajectory at the same time. Plans are always made on the driver's machine: a Ray flight
receives the driver's plan files (:func:`driver_plan_files`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from decm_mj.experiments.resolve import Flight, PlanRequest
from decm_mj.experiments.store.worker import crashed_plan, plan_job


def plan_requests(flights: Sequence[Flight]) -> list[PlanRequest]:
    """The distinct plan requests of the flights, in a stable order."""
    return sorted(dict.fromkeys(f.plan_request for f in flights), key=lambda r: str(r.identity))


#: The suffix of a damaged plan-cache entry moved aside (kept for inspection).
CORRUPT_SUFFIX = ".corrupt"


class DamagedPackagePlan(ValueError):
    """A plan shipped with the package cannot be read (one line naming it)."""


def _readable(path: Path, load) -> str | None:
    """None when ``load(path)`` reads the file, else why not."""
    try:
        load(path)
    except Exception as exc:  # any reader failure: a damaged entry
        return f"{type(exc).__name__}: {exc}"
    return None


def _move_aside(path: Path, problem: str, writable: Path, log) -> None:
    """Move a damaged cache entry (and its .json sidecar) aside so it is made again; an
    entry of a read-only directory (the package's committed plans) is an error naming it."""
    if path.parent.resolve() != Path(writable).resolve():
        raise DamagedPackagePlan(f"plan cache entry {path} cannot be read ({problem}) and "
                                 f"is not in the user cache {writable}: reinstall decm-mj")
    aside = path.with_name(path.name + CORRUPT_SUFFIX)
    os.replace(path, aside)
    sidecar = path.with_suffix(".json")
    if sidecar.is_file():
        os.replace(sidecar, sidecar.with_name(sidecar.name + CORRUPT_SUFFIX))
    log(f"plan cache entry {path} cannot be read ({problem}): moved aside to {aside.name}; "
        f"it is made again")


def repair_cache_entries(request: PlanRequest, log=print) -> list[Path]:
    """Load the cached files of ``request`` (its plan, and its consistent reference when it
    flies one) and move aside each that cannot be read, naming it (``log``), so that the
    plan job makes it again; returns the files moved aside. A damaged committed plan is a
    DamagedPackagePlan naming it."""
    from decm_mj.planning.cache import default_cache, load_plan, plan_key
    from decm_mj.planning.consistent import (
        ConsistentReference,
        reference_file_name,
        reference_key,
    )

    spec, cache = request.spec, default_cache()
    key = plan_key(spec.planned_start, spec.target, request.planner_model(),
                   request.planner_settings(), obstacles=spec.obstacles)
    moved, plan = [], None
    for directory in cache.read_dirs:
        for path in sorted(Path(directory).glob(f"*-{key[:16]}.npz")):
            problem = _readable(path, load_plan)
            if problem is not None:
                _move_aside(path, problem, cache.write_dir, log)
                moved.append(path)
            elif plan is None and load_plan(path)[1] == key:
                plan = load_plan(path)[0]
    if plan is not None and request.reference == "consistent":
        name = reference_file_name(reference_key(plan.trajectory, request.learned_model))
        for directory in cache.read_dirs:
            path = Path(directory) / name
            if path.is_file():
                problem = _readable(path, ConsistentReference.load)
                if problem is not None:
                    _move_aside(path, problem, cache.write_dir, log)
                    moved.append(path)
    return moved


def _cached(request: PlanRequest) -> bool:
    try:
        return request.is_cached()
    except Exception:  # the plan job reports it
        return False


def prepare_plans(flights: Sequence[Flight], executor, *, progress: bool = False,
                  log=print) -> list[dict]:
    """Load or make every plan the flights need (one job per plan not cached yet, on
    ``executor``); a damaged cache entry is named, moved aside and made again
    (:func:`repair_cache_entries`). Returns one dict per plan: {task, learning, margin,
    state_margin, reference, status, hit, reference_hit, wall_time_s, reason}. Ctrl-C
    raises KeyboardInterrupt."""
    from decm_mj.simulation.progress import progress_or_null

    requests = plan_requests(flights)
    results: dict[int, dict] = {}
    todo = []
    for i, request in enumerate(requests):
        try:
            repair_cache_entries(request, log)
        except DamagedPackagePlan:
            raise
        except Exception:  # a request that cannot even be keyed: its plan job reports it
            pass
        if _cached(request):
            results[i] = {"status": "ok", "hit": True, "reference_hit": True,
                          "wall_time_s": 0.0, "reason": None}
        else:
            todo.append((i, (request,)))
    if todo:
        bar = progress_or_null(len(todo), desc="plans", unit="plan", enabled=progress,
                               dynamic_ncols=True)

        def on_result(i: int, result: dict) -> None:
            results[i] = result
            bar.update(1)

        try:
            executor.run(plan_job, todo, on_result, crashed_plan)
        finally:
            bar.close()
    keys = ("task", "learning", "margin", "state_margin", "reference")
    return [{**dict(zip(keys, r.identity, strict=True)), **results[i]}
            for i, r in enumerate(requests)]


def plans_made_text(plans: Sequence[dict]) -> list[str]:
    """The lines a driver logs about its plans: how many it made, which failed."""
    made = [p for p in plans if p["status"] == "ok" and not p["hit"]]
    lines = []
    if made:
        lines.append(f"planned {len(made)} trajectories in "
                     f"{sum(p['wall_time_s'] for p in made):.1f} s (cached for the next runs)")
    lines += [f"plan {p['task']}/{p['learning']}/{p['margin']} failed: {p['reason']}"
              for p in plans if p["status"] != "ok"]
    return lines


def driver_plan_files(flights: Sequence[Flight]) -> dict[str, bytes]:
    """{file name: bytes} of the cached plans the flights use and their consistent
    references (for workers elsewhere)."""
    files: dict[str, bytes] = {}
    for request in plan_requests(flights):
        try:
            paths = request.cached_files()
        except Exception:  # the flights report it themselves
            continue
        for path in paths:
            files[path.name] = path.read_bytes()
    return files


__all__ = ["CORRUPT_SUFFIX", "DamagedPackagePlan", "driver_plan_files", "plan_requests",
           "plans_made_text", "prepare_plans", "repair_cache_entries"]
