"""The controllers a flight can use, each declared once (:class:`ControllerSpec`).

A declaration says how the controller is built from a flight's context
(:class:`BuildContext`), whether it needs a contraction metric, whether its estimator runs
at the run's estimator period, whether it uses an estimation error bound, which of the run
settings apply to it (the others are written as null in summary.json) and which fields it
adds to the summary. :data:`CONTROLLERS` holds the declarations, in the order the
experiments report them; ``decm_mj.controllers.CONTROLLER_NAMES`` and the choices of
``decm-mj run --controller`` come from it. The flight (:mod:`decm_mj.experiments.flight`)
asks the declaration and never branches on a controller's name.

This is the interface a user's own controller will declare itself with; keep it small.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from decm_mj.params import DisturbanceBounds

#: The run settings that apply to some controllers only, in the order summary.json writes
#: them (a setting that does not apply to the flight's controller is written as null).
CONTROLLER_SETTINGS = ("law", "metric", "filter_kf", "eeb", "estimator_dt", "adaptation_gain",
                       "predictor", "assumed_delay_ms", "assumed_motor_tau")
#: Delay predictors of the contraction controllers: none, or a model-based prediction of
#: the state when the delayed command arrives.
PREDICTORS = ("none", "model")


@dataclass(frozen=True)
class BuildContext:
    """What a controller is built from: the run's settings (a
    :class:`decm_mj.experiments.settings.RunSettings`), the metric (None for a controller
    that uses none), the reference to track, the learned model (None without learning) and
    extra keyword arguments for the builder (``options``, e.g. ``predictor``,
    ``assumed_delay`` in s)."""

    settings: Any
    metric: Any
    reference: Any
    learned_model: Any = None
    options: Mapping[str, Any] = field(default_factory=dict)


def _no_fields(controller, settings) -> dict:
    return {}


def _no_values(settings) -> dict:
    return {}


@dataclass(frozen=True)
class ControllerSpec:
    """The declaration of one controller.

    name: the ``--controller`` value; description: its words in ``--help`` (an empty one
    shares the next controller's); builder: ``"module:function"`` of its builder,
    function(context) -> a :class:`decm_mj.types.Controller` (imported when a controller
    is built, see :meth:`build`); uses_metric: needs the run's
    contraction metric (``--metric``; without it the energy monitors ``rre_violations`` and
    ``geodesic_failures`` are null); uses_estimator: its disturbance estimator runs every
    ``estimator_dt`` (validated by the simulation); uses_eeb: it assumes an estimation error
    bound (``eeb_violations`` is counted, else null); settings: the names of
    :data:`CONTROLLER_SETTINGS` that apply to it; setting_values(settings) -> the values
    summary.json states for some of them when they are not the run setting itself (RCCM's
    bound b_d); summary_fields(controller, settings) -> the fields it adds to the summary's
    results after the flight.
    """

    name: str
    description: str
    builder: str
    uses_metric: bool = True
    uses_estimator: bool = False
    uses_eeb: bool = False
    settings: frozenset[str] = frozenset()
    setting_values: Callable[[Any], dict] = _no_values
    summary_fields: Callable[[Any, Any], dict] = _no_fields

    def __post_init__(self) -> None:
        unknown = sorted(set(self.settings) - set(CONTROLLER_SETTINGS))
        if unknown:
            raise ValueError(f"controller {self.name!r} declares unknown settings {unknown}; "
                             f"valid: {', '.join(CONTROLLER_SETTINGS)}")

    def build(self, context: BuildContext):
        """A new controller for ``context`` (the builder imported on first use)."""
        module, _, function = self.builder.partition(":")
        return getattr(importlib.import_module(module), function)(context)

    def applies(self, setting: str) -> bool:
        """Whether the run setting ``setting`` applies to this controller (settings outside
        :data:`CONTROLLER_SETTINGS` apply to every controller)."""
        return setting not in CONTROLLER_SETTINGS or setting in self.settings


def _geodesic_fields(controller, settings) -> dict:
    """The geodesic solver's timing (us per control sample; null when none was solved) and,
    for an adaptive controller, its final parameter estimate."""
    us = np.asarray(getattr(controller, "geodesic_us", []), dtype=float)
    out = {"geodesic_median_us": float(np.median(us)) if us.size else None,
           "geodesic_p99_us": float(np.percentile(us, 99)) if us.size else None}
    theta = getattr(controller, "theta", None)
    if theta is not None and np.size(theta):
        out["adaptive_theta_final"] = [float(v) for v in np.ravel(theta)]
    return out


_CONTRACTION = "decm_mj.controllers.builders:contraction"
_METRIC_SETTINGS = frozenset({"law", "metric", "predictor", "assumed_delay_ms"})
#: the predictor's motor-lag model (not for Ad-CCM, whose adaptation has no lag model)
_LAG_MODEL = frozenset({"assumed_motor_tau"})

CONTROLLERS: tuple[ControllerSpec, ...] = (
    ControllerSpec("de-ccm", "the paper's method: CCM with disturbance estimation",
                   _CONTRACTION, uses_estimator=True, uses_eeb=True,
                   settings=_METRIC_SETTINGS | _LAG_MODEL | {"filter_kf", "eeb", "estimator_dt"},
                   summary_fields=_geodesic_fields),
    ControllerSpec("ccm", "", _CONTRACTION, settings=_METRIC_SETTINGS | _LAG_MODEL,
                   summary_fields=_geodesic_fields),
    # RCCM's bound is b_d (ContractionSettings.rccm_eeb), not the --eeb setting
    ControllerSpec("rccm", "", _CONTRACTION, uses_eeb=True,
                   settings=_METRIC_SETTINGS | _LAG_MODEL | {"eeb"},
                   setting_values=lambda settings: {"eeb": DisturbanceBounds().bound},
                   summary_fields=_geodesic_fields),
    ControllerSpec("ad-ccm", "the paper's baselines", _CONTRACTION,
                   settings=_METRIC_SETTINGS | {"adaptation_gain"},
                   summary_fields=_geodesic_fields),
    ControllerSpec("lqr", "a simple baseline: LQR about hover along the plan, no metric, no "
                   "disturbance compensation", "decm_mj.controllers.builders:lqr",
                   uses_metric=False, summary_fields=_geodesic_fields),
)


def controller_names() -> tuple[str, ...]:
    """The names of the declared controllers, in :data:`CONTROLLERS` order."""
    return tuple(spec.name for spec in CONTROLLERS)


def controller_spec(name: str) -> ControllerSpec:
    """The declaration of controller ``name``; ValueError listing the valid names."""
    for spec in CONTROLLERS:
        if spec.name == name:
            return spec
    raise ValueError(f"unknown controller {name!r}; valid: {', '.join(controller_names())}")


def controller_help() -> str:
    """One line describing every controller (``decm-mj run --help``): the names, each group
    followed by its description."""
    parts, group = [], []
    for spec in CONTROLLERS:
        group.append(spec.name)
        if spec.description:
            parts.append(f"{', '.join(group)} ({spec.description})")
            group = []
    if group:
        parts.append(", ".join(group))
    return ", ".join(parts)


def controllers_where(setting: str) -> tuple[str, ...]:
    """The controllers a run setting applies to."""
    return tuple(spec.name for spec in CONTROLLERS if spec.applies(setting))


__all__ = ["CONTROLLERS", "CONTROLLER_SETTINGS", "PREDICTORS", "BuildContext",
           "ControllerSpec", "controller_help", "controller_names", "controller_spec",
           "controllers_where"]
