"""The plan-level sufficient conditions of Theorem 1 for a flight (the certificate block's
``plan_conditions``): x(0) and x* in X, u* + d_hat in U minus D, u* in U minus the
delta_u^L(t) ball, and the tube around x* inside X
(:func:`decm_mj.estimation.theorem.check_theorem1`).

They are sufficient, not necessary, and the reference setup does not meet them (U minus D
excludes hover; docs/findings.md, *The paper's bounds in this setup*): reported beside the
per-sample check, never deciding ``held``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.estimation.estimator import EstimatorSettings
from decm_mj.estimation.theorem import ControlEffortGain, check_theorem1, control_effort_gain

#: Sampling step of the plan for the check (s).
PLAN_CHECK_DT = 0.01

_NOTE = ("Theorem 1's plan-level sufficient conditions; the reference setup does not meet "
         "them (U minus D excludes hover), so they are reported, not deciding held")


@dataclass(frozen=True)
class _GainInputs:
    """The inputs of Lemma 5's gain, compared and hashed by ``key`` alone (the metric file
    and its SHA-256, the learning setting and its file's SHA-256): the loaded metric and
    model ride along."""

    key: tuple
    metric: Any = field(compare=False)
    model: Any = field(compare=False)


@lru_cache(maxsize=8)
def _gain(inputs: _GainInputs) -> ControlEffortGain:
    """Lemma 5's gain of a metric and a learned model, once per pair of file contents (the
    SHA-256s are part of the key, so a changed file is recomputed)."""
    return control_effort_gain(inputs.metric, d_hat=inputs.model)


def plan_conditions(plan, x0: np.ndarray, metric: Metric, learned_model,
                    estimator: EstimatorSettings, metric_file: tuple[str, str],
                    learning: tuple[str, str | None]) -> dict:
    """The ``plan_conditions`` group of a flight: its plan (a PlanResult), its actual start
    x0 (6,), the metric, the learned model (None: no learning; its ``meta["ueb_tightest"]``
    is delta_tilde, without one the conditions are not evaluated) and the estimator
    settings whose EEB schedule delta_de(t) the effort bound uses; metric_file (path,
    SHA-256) and learning (the learning setting, its file's SHA-256 or None) identify the
    gain's inputs."""
    t, x, u = plan.trajectory.dense(PLAN_CHECK_DT)
    delta_tilde = None
    if learned_model is not None:
        delta_tilde = (getattr(learned_model, "meta", None) or {}).get("ueb_tightest")
        if delta_tilde is None:
            return {"hold": None, "conditions": [], "note": "the learned model carries no "
                    "uniform error bound (delta_tilde): not evaluated"}
    gain = _gain(_GainInputs((str(metric_file[0]), str(metric_file[1]), *learning), metric,
                             learned_model))
    check = check_theorem1(t, x, u, np.asarray(x0, dtype=float), metric, d_hat=learned_model,
                           model_error_bound=delta_tilde, settings=estimator, gain=gain)
    return {"hold": check.all_hold,
            "conditions": [{"label": c.label, "holds": c.holds, "detail": c.detail}
                           for c in check.conditions],
            "note": _NOTE}


__all__ = ["PLAN_CHECK_DT", "plan_conditions"]
