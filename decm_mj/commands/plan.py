"""``decm-mj plan``: plan a task (cached), and write the plan files into a directory.

Files written into ``out_dir`` (the planner output of docs/run-contract.md):

* ``plan.npz``: t (T,) s, x (T, 6), u (T, 2) N sampled every 1 ms from the collocation
  polynomials (t_final included);
* ``trajectory.npz``: the Hermite-Simpson knot arrays (load with
  :meth:`decm_mj.planning.trajectory.Trajectory.load` for the exact interpolant);
* ``plan.json``: cost_J, arrival_time_s, status, solve_time_s, clearance_margin_m, the
  learning case, the cache key and whether it was a cache hit, the planner settings and
  the dynamic-feasibility report;
* ``plan.png``: the path among the obstacles.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from decm_mj.dynamics.disturbance import DEFAULT_SIGN
from decm_mj.fileio import json_default
from decm_mj.params import TaskSpec
from decm_mj.planning.cache import PlanCache, cached_plan, default_cache, for_task
from decm_mj.planning.model import PLAN_MODELS, DisturbanceModel, resolve_learning
from decm_mj.planning.planner import (
    PLANNER_VERSION,
    PlannerSettings,
    PlanResult,
    plan_task,
    resolve_margin,
)
from decm_mj.recording.plan_figure import plot_plan
from decm_mj.task_files import resolve_task

PLAN_SAMPLE_DT = 1e-3


def plan_command(task: str | TaskSpec, learning: str | DisturbanceModel | None,
                 out_dir: str | os.PathLike, margin: str | float = "body", *,
                 settings: PlannerSettings | None = None,
                 use_cache: bool = True, cache: PlanCache | None = None,
                 disturbance_sign: float = DEFAULT_SIGN,
                 with_hit: bool = False) -> PlanResult | tuple[PlanResult, bool]:
    """Plan ``task`` (a built-in name, the path of a TOML task file, a task plugin, as
    ``decm-mj run --task`` takes it, or a TaskSpec) with the ``learning`` case's model (a
    case name, the path of a learned-model file written by ``decm-mj train --out``, or a
    model object) and write the plan files.

    ``margin``: ``body`` (default), ``paper`` or metres; it overrides ``settings.margin``.
    ``use_cache=False`` always replans (and stores nothing); ``with_hit=True`` returns
    (result, cache hit) instead of the result (on a hit, ``solve_time_s`` is the time the
    cached plan took when it was solved, not now). Errors of the planner
    propagate (ValueError / InfeasibleSettingsError for bad input, PlanningError with
    Ipopt's status); nothing is written then.
    """
    from decm_mj.experiments.outputs import check_output_dir, write_manifest

    out = check_output_dir(out_dir)  # before planning: a bad --out is bad input
    spec = task if isinstance(task, TaskSpec) else resolve_task(task)[0]
    if isinstance(learning, str) and learning.strip().lower() not in PLAN_MODELS:
        from decm_mj.experiments.resolve import planner_model

        # the path of a learned-model file (as in `decm-mj run --learning PATH`); an unknown
        # name or a bad file is a ValueError naming it
        learning = planner_model(learning)
    case, model = resolve_learning(learning, disturbance_sign)
    margin_m = resolve_margin(margin)
    # a task file's horizon bounds and guess waypoint, as `decm-mj run` plans it
    s = for_task(dataclasses.replace(settings or PlannerSettings(), margin=margin_m), spec)
    if use_cache:
        label = f"{spec.name}-{case}-{margin if isinstance(margin, str) else margin_m}"
        result, key, hit = cached_plan(spec, model, s, cache=cache or default_cache(),
                                       label=label)
    else:
        result, key, hit = plan_task(spec, model, s), "", False

    out.mkdir(parents=True, exist_ok=True)
    t, x, u = result.trajectory.dense(PLAN_SAMPLE_DT)
    np.savez_compressed(out / "plan.npz", t=t, x=x, u=u)
    result.trajectory.save(out / "trajectory.npz")
    plot_plan(result.trajectory, out / "plan.png", result.margin_m, obstacles=spec.obstacles,
              title=(f"{spec.name}, learning {case}: J = {result.cost_J:.1f}, "
                     f"T_a = {result.arrival_time_s:.2f} s, margin {result.margin_m:.3f} m"))
    info = {
        "task": spec.name,
        "learning": case,
        "model": result.model,
        "cost_J": result.cost_J,
        "arrival_time_s": result.arrival_time_s,
        "status": result.status,
        "solve_time_s": result.solve_time_s,
        "iterations": result.iterations,
        "clearance_margin_m": result.margin_m,
        "margin": margin if isinstance(margin, str) else margin_m,
        "start": list(result.start),
        "goal": list(result.goal),
        "cache_key": key,
        "cache_hit": hit,  # on a hit, solve_time_s is the original solve's
        "sample_dt_s": PLAN_SAMPLE_DT,
        "planner_version": PLANNER_VERSION,
        "settings": result.settings.to_dict(),
        "feasibility": result.feasibility.to_dict(),
        "files": ["plan.npz", "trajectory.npz", "plan.json", "plan.png"],
    }
    (out / "plan.json").write_text(json.dumps(info, indent=1, default=json_default) + "\n")
    write_manifest(out, info["files"], "decm-mj plan")
    return (result, hit) if with_hit else result


__all__ = ["PLAN_SAMPLE_DT", "plan_command"]
