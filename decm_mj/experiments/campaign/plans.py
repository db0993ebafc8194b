"""The plans a store's flights need (and their consistent references), made before the
flights, on the store's executors.

Each plan is cached by its own key (:func:`decm_mj.planning.cache.plan_key`: start, goal,
the planner's disturbance model, the planner settings), independent of a flight's address.
:func:`prepare_plans` looks every distinct (task, learning, margin) of the flights up in the
cache in the driver and computes the missing ones as jobs on the executors of
:mod:`~decm_mj.experiments.campaign.executors` (the local pool, or this process for
``inline``), one job per plan, so that parallel flights never plan the same trajectory at
the same time. Plans are always made on the driver's machine: a Ray flight receives the
driver's plan files (:func:`~decm_mj.experiments.campaign.flights.driver_plan_files`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence

from decm_mj.experiments.flight import RunSettings, learned_models, planner_settings
from decm_mj.experiments.flight import flight_task as _flight_task


def check_jobs(jobs: int | None) -> int:
    """The number of local workers: ``jobs``, or the CPU count when None (ValueError for
    anything but a positive integer)."""
    if jobs is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


def missing_learning_cases(cases: Iterable[str]) -> dict[str, str]:
    """{learning case: reason} for the cases whose learned model cannot be loaded."""
    from decm_mj.learning import LearnedModelError, load_learned_model

    missing: dict[str, str] = {}
    for case in sorted(set(cases)):
        if case == "none":
            continue
        try:
            load_learned_model(case)
        except LearnedModelError as exc:  # includes ModelArtifactMissingError
            missing[case] = (f"learned model {case!r} unavailable ({exc}); make it with "
                             f"`decm-mj train --model {case}`")
    return missing


def flight_task_spec(task: str):
    """The TaskSpec of a ``task`` setting (built-in, task file or plugin)."""
    return _flight_task(type("TaskSetting", (), {"task": task})())


def ensure_plan(task: str, learning: str, margin, state_margin: float = 0.0) -> dict:
    """Load or compute (and cache) the plan a run of (task, learning, margin, state margin)
    uses, exactly as :func:`decm_mj.experiments.flight.run_flight` requests it, and its
    consistent reference (:mod:`decm_mj.planning.consistent`, the default reference; made
    here so that parallel flights never build the same one). Returns {status, hit (the
    plan's), reference_hit, wall_time_s, reason} (an exception is recorded, never raised:
    the flights that need the plan report it too)."""
    tic = time.perf_counter()
    try:
        from decm_mj.planning.cache import cached_plan
        from decm_mj.planning.consistent import consistent_reference

        learned, planner_model, _ = learned_models(learning)
        spec = flight_task_spec(task)
        plan, _, hit = cached_plan(spec, planner_model,
                                   planner_settings(margin, state_margin, spec))
        _, reference_hit = consistent_reference(plan.trajectory, learned)
        return {"status": "ok", "hit": bool(hit), "reference_hit": bool(reference_hit),
                "wall_time_s": time.perf_counter() - tic, "reason": None}
    except Exception as exc:
        return {"status": "error", "hit": False, "reference_hit": False,
                "wall_time_s": time.perf_counter() - tic,
                "reason": f"{type(exc).__name__}: {exc}"}


def _cached(task: str, learning: str, margin, state_margin: float = 0.0) -> bool:
    """Whether the plan of (task, learning, margins) and its consistent reference are in the
    cache (looked up in the driver, without planning)."""
    from decm_mj.experiments.campaign.flights import cached_plan_files

    try:
        return len(cached_plan_files(task, learning, margin, state_margin)) == 2
    except Exception:  # ensure_plan reports it
        return False


def _crashed_plan(exc: BaseException) -> dict:
    return {"status": "error", "hit": False, "reference_hit": False, "wall_time_s": 0.0,
            "reason": f"the worker process died ({type(exc).__name__}: {exc})"}


def prepare_plans(flights: Sequence[RunSettings], *, jobs: int | None = None,
                  progress: bool = True, inline: bool = False) -> list[dict]:
    """Load or compute every plan the flights (RunSettings, or objects with ``.settings``)
    need, one job per distinct (task, learning, margin) that is not cached yet, on ``jobs``
    local workers (in this process with ``inline`` or one worker). Flights whose learned
    model is missing are left out. Returns one dict per plan: {task, learning, margin, status, hit,
    wall_time_s, reason}. Ctrl-C raises KeyboardInterrupt."""
    from decm_mj.experiments.campaign import executors

    workers = check_jobs(jobs)
    settings = [getattr(f, "settings", f) for f in flights]
    missing = missing_learning_cases(s.learning for s in settings)
    plans = sorted({(s.task, s.learning, s.margin, s.state_margin)
                    for s in settings if s.learning not in missing}, key=str)
    results: dict[int, dict] = {}
    todo = []
    for i, plan in enumerate(plans):
        if _cached(*plan):
            results[i] = {"status": "ok", "hit": True, "reference_hit": True,
                          "wall_time_s": 0.0, "reason": None}
        else:
            todo.append((i, plan))
    if todo:
        from decm_mj.simulation.progress import progress_or_null

        bar = progress_or_null(len(todo), desc="plans", unit="plan", enabled=progress,
                               dynamic_ncols=True)

        def on_result(i: int, result: dict) -> None:
            results[i] = result
            bar.update(1)

        try:
            if inline or workers == 1:
                executors.run_inline(todo, on_result, fn=ensure_plan)
            else:
                executors.run_local(todo, min(workers, len(todo)), on_result, fn=ensure_plan,
                                    crashed=_crashed_plan)
        finally:
            bar.close()
    return [{"task": t, "learning": lc, "margin": m, "state_margin": sm, **results[i]}
            for i, (t, lc, m, sm) in enumerate(plans)]


__all__ = ["check_jobs", "ensure_plan", "missing_learning_cases", "prepare_plans"]
