"""``decm-mj plan``: plan a task (cached), and write the plan files into a directory.

Files written into ``out_dir`` (DESIGN.md section 3, planner output):

* ``plan.npz``: t (T,) s, x (T, 6), u (T, 2) N sampled every 1 ms from the collocation
  polynomials (t_final included);
* ``trajectory.npz``: the Hermite-Simpson knot arrays (load with
  :meth:`decm_mj.trajectory.Trajectory.load` for the exact interpolant);
* ``plan.json``: cost_J, arrival_time_s, status, solve_time_s, clearance_margin_m, the
  learning case, the cache key and whether it was a cache hit, the planner settings and
  the dynamic-feasibility report;
* ``plan.png``: the path among the obstacles.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from .disturbance import DEFAULT_SIGN
from .params import get_task
from .plan_cache import PlanCache, cached_plan, default_cache
from .plan_plot import plot_plan
from .planner import PLANNER_VERSION, PlannerSettings, PlanResult, plan_task, resolve_margin
from .planning_model import (
    DisturbanceModel,
    MLPDisturbanceModel,
    PaperDisturbanceModel,
    as_model,
)

#: Learning cases of the paper plus "true" (plan with the true d(x), for comparisons).
LEARNING_CASES = ("none", "poor", "moderate", "good", "true")
PLAN_SAMPLE_DT = 1e-3


def resolve_learning(learning: str | DisturbanceModel | None,
                     disturbance_sign: float = DEFAULT_SIGN
                     ) -> tuple[str, DisturbanceModel | None]:
    """(case name, planning model) for a learning case name or a model object.

    ``none`` -> no model (d_hat = 0); ``true`` -> the paper's d(x) with the given sign;
    ``poor``/``moderate``/``good`` -> ``decm_mj.learning.load_learned_model(name)``, which
    must satisfy :class:`decm_mj.planning_model.DisturbanceModel` (casadi expression).
    """
    if learning is None:
        return "none", None
    if not isinstance(learning, str):
        return str(getattr(learning, "name", "custom")), as_model(learning)
    name = learning.strip().lower()
    if name == "none":
        return name, None
    if name == "true":
        return name, PaperDisturbanceModel(disturbance_sign)
    if name not in LEARNING_CASES:
        raise ValueError(
            f"unknown learning case {learning!r}; valid: {', '.join(LEARNING_CASES)}")
    from .learning import load_learned_model  # lazy: the learner's package

    return name, as_network_model(load_learned_model(name), name)


def as_network_model(model, name: str = "mlp") -> DisturbanceModel:
    """The learner's exported network (an object with ``weights``, ``biases``,
    ``activation`` and ``architecture["input_indices"]``) as an
    :class:`MLPDisturbanceModel` with the same weights, whose casadi expression takes all
    collocation points at once (a 256-256-64-8 network plans several times faster than
    mapped one state at a time). Other models are returned as they are (protocol-checked).
    """
    weights = getattr(model, "weights", None)
    arch = getattr(model, "architecture", None)
    if weights is None or not isinstance(arch, dict) or "input_indices" not in arch:
        return as_model(model)
    return MLPDisturbanceModel(tuple(weights), tuple(model.biases), activation=model.activation,
                               input_indices=tuple(arch["input_indices"]), name=name)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-serializable: {value!r}")


def plan_command(task: str, learning: str | DisturbanceModel | None, out_dir: str | os.PathLike,
                 margin: str | float = "body", *, settings: PlannerSettings | None = None,
                 use_cache: bool = True, cache: PlanCache | None = None,
                 disturbance_sign: float = DEFAULT_SIGN) -> PlanResult:
    """Plan ``task`` with the ``learning`` case's model and write the plan files.

    ``margin``: ``body`` (default), ``paper`` or metres; it overrides ``settings.margin``.
    ``use_cache=False`` always replans (and stores nothing). Errors of the planner
    propagate (ValueError / InfeasibleSettingsError for bad input, PlanningError with
    Ipopt's status); nothing is written then.
    """
    spec = get_task(task)
    case, model = resolve_learning(learning, disturbance_sign)
    margin_m = resolve_margin(margin)
    s = dataclasses.replace(settings or PlannerSettings(), margin=margin_m)
    if use_cache:
        label = f"{spec.name}-{case}-{margin if isinstance(margin, str) else margin_m}"
        result, key, hit = cached_plan(spec, model, s, cache=cache or default_cache(),
                                       label=label)
    else:
        result, key, hit = plan_task(spec, model, s), "", False

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t, x, u = result.trajectory.dense(PLAN_SAMPLE_DT)
    np.savez_compressed(out / "plan.npz", t=t, x=x, u=u)
    result.trajectory.save(out / "trajectory.npz")
    plot_plan(result.trajectory, out / "plan.png", result.margin_m,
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
        "cache_hit": hit,
        "sample_dt_s": PLAN_SAMPLE_DT,
        "planner_version": PLANNER_VERSION,
        "settings": result.settings.to_dict(),
        "feasibility": result.feasibility.to_dict(),
        "files": ["plan.npz", "trajectory.npz", "plan.json", "plan.png"],
    }
    (out / "plan.json").write_text(json.dumps(info, indent=1, default=_json_default) + "\n")
    return result


__all__ = ["LEARNING_CASES", "PLAN_SAMPLE_DT", "as_network_model", "plan_command",
           "resolve_learning"]
