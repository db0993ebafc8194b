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

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from decm_mj.params import DisturbanceBounds
from decm_mj.plugins import BUILT_IN, PluginError, PluginSource, Registry, load_target

#: The run settings that apply to some controllers only, in the order summary.json writes
#: them (a setting that does not apply to the flight's controller is written as null).
CONTROLLER_SETTINGS = ("law", "robust_term", "metric", "filter_kf", "eeb", "estimator_dt",
                       "adaptation_gain", "predictor", "assumed_delay_ms", "assumed_motor_tau")
#: Delay predictors of the contraction controllers: none, or a model-based prediction of
#: the state when the delayed command arrives.
PREDICTORS = ("none", "model")


@dataclass(frozen=True)
class BuildContext:
    """What a controller is built from: the run's settings (a
    :class:`decm_mj.experiments.settings.RunSettings`), the metric (None for a controller
    that uses none), the reference to track, the learned model (None without learning) and
    extra keyword arguments for the builder (``options``, e.g. ``predictor``,
    ``assumed_delay`` in s) and the flight's task (a :class:`decm_mj.params.TaskSpec`)."""

    settings: Any
    metric: Any
    reference: Any
    learned_model: Any = None
    options: Mapping[str, Any] = field(default_factory=dict)
    task: Any = None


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
    user_context: the builder is a user's factory, called with the frozen
    :class:`~decm_mj.controllers.plugin.ControllerContext` instead of the BuildContext;
    uses_learning: a user factory's context carries the learned model.
    compiled_step: its whole per-sample step is one compiled call (the batched closed loop,
    :mod:`decm_mj.simulation.batch_loop`, can fly it; Ad-CCM's adaptive term is Python).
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
    user_context: bool = False
    uses_learning: bool = False
    compiled_step: bool = False

    def __post_init__(self) -> None:
        unknown = sorted(set(self.settings) - set(CONTROLLER_SETTINGS))
        if unknown:
            raise ValueError(f"controller {self.name!r} declares unknown settings {unknown}; "
                             f"valid: {', '.join(CONTROLLER_SETTINGS)}")

    def build(self, context: BuildContext):
        """A new controller for ``context`` (the builder imported on first use; a user's
        factory gets the frozen ControllerContext and its result is checked: PluginError
        for a factory that raises, rejects an option or returns no controller)."""
        builder = load_target("controller", self.builder)
        if not self.user_context:
            return builder(context)
        from decm_mj.controllers.plugin import build_user_controller

        return build_user_controller(self, builder, context)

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
_METRIC_SETTINGS = frozenset({"law", "robust_term", "metric", "predictor", "assumed_delay_ms"})
#: the predictor's motor-lag model (not for Ad-CCM, whose adaptation has no lag model)
_LAG_MODEL = frozenset({"assumed_motor_tau"})

def _rccm_values(settings) -> dict:
    # RCCM's bound is b_d (ContractionSettings.rccm_eeb), not the --eeb setting
    return {"eeb": DisturbanceBounds().bound}


# The built-in declarations, each a module attribute so that the plugin rule names them as
# any plugin ("decm_mj.controllers.registry:DE_CCM"): the paper's baselines have no path of
# their own.
DE_CCM = ControllerSpec("de-ccm", "the paper's method: CCM with disturbance estimation",
                        _CONTRACTION, uses_estimator=True, uses_eeb=True,
                        settings=_METRIC_SETTINGS | _LAG_MODEL | {"filter_kf", "eeb",
                                                                  "estimator_dt"},
                        summary_fields=_geodesic_fields, compiled_step=True)
CCM = ControllerSpec("ccm", "", _CONTRACTION, settings=_METRIC_SETTINGS | _LAG_MODEL,
                     summary_fields=_geodesic_fields, compiled_step=True)
RCCM = ControllerSpec("rccm", "", _CONTRACTION, uses_eeb=True,
                      settings=_METRIC_SETTINGS | _LAG_MODEL | {"eeb"},
                      setting_values=_rccm_values,
                      summary_fields=_geodesic_fields, compiled_step=True)
AD_CCM = ControllerSpec("ad-ccm", "the paper's baselines", _CONTRACTION,
                        settings=_METRIC_SETTINGS | {"adaptation_gain"},
                        summary_fields=_geodesic_fields)
LQR = ControllerSpec("lqr", "a simple baseline: LQR about hover along the plan, no metric, "
                     "no disturbance compensation", "decm_mj.controllers.builders:lqr",
                     uses_metric=False, summary_fields=_geodesic_fields)

CONTROLLERS: tuple[ControllerSpec, ...] = (DE_CCM, CCM, RCCM, AD_CCM, LQR)
_BUILTIN_ATTRS = {"de-ccm": "DE_CCM", "ccm": "CCM", "rccm": "RCCM", "ad-ccm": "AD_CCM",
                  "lqr": "LQR"}
#: The controller plugins: the built-ins above, the ``decm_mj.controllers`` entry points and
#: ``module:attribute`` strings (:mod:`decm_mj.plugins`).
CONTROLLER_PLUGINS = Registry("controller", {
    spec.name: f"decm_mj.controllers.registry:{_BUILTIN_ATTRS[spec.name]}"
    for spec in CONTROLLERS})


def controller_names() -> tuple[str, ...]:
    """The names of the built-in controllers, in :data:`CONTROLLERS` order (the installed
    entry points and import strings are resolved by :func:`controller_spec`)."""
    return tuple(spec.name for spec in CONTROLLERS)


def _plugin_spec(name: str, obj, source: PluginSource):
    """The ControllerSpec of a resolved plugin object (a ControllerSpec, renamed to the name
    it was given by, or a factory); PluginError for anything else."""
    from dataclasses import replace

    from decm_mj.controllers.plugin import summary_fields

    if isinstance(obj, ControllerSpec):
        return replace(obj, name=name)
    if not callable(obj):
        raise PluginError(f"controller {name!r} is {obj!r}: neither a ControllerSpec nor a "
                          "factory(context) -> controller")
    return ControllerSpec(
        name, str(getattr(obj, "description", "") or f"user controller {source.target}"),
        source.target, uses_metric=bool(getattr(obj, "uses_metric", False)),
        settings=frozenset({"metric"}) if getattr(obj, "uses_metric", False) else frozenset(),
        summary_fields=summary_fields, user_context=True,
        uses_learning=bool(getattr(obj, "uses_learning", False)))


@functools.lru_cache(maxsize=64)
def _resolve(name: str) -> tuple[ControllerSpec, PluginSource]:
    obj, source = CONTROLLER_PLUGINS.resolve(name)
    if source.origin == BUILT_IN:
        return obj, source
    return _plugin_spec(name, obj, source), source


def resolve_controller(name: str) -> tuple[ControllerSpec, PluginSource | None]:
    """The declaration of controller ``name`` and its PluginSource (None for a built-in):
    a built-in's, or a plugin's (an entry point or ``module:attribute`` giving a
    ControllerSpec or a factory, see :mod:`decm_mj.controllers.plugin`); ValueError
    (PluginError) listing the valid names."""
    for spec in CONTROLLERS:
        if spec.name == name:
            return spec, None
    if not isinstance(name, str) or not CONTROLLER_PLUGINS.is_known(name):
        raise PluginError(f"unknown controller {name!r}; valid: "
                          f"{', '.join(CONTROLLER_PLUGINS.names())} or module:attribute")
    return _resolve(name)


def controller_spec(name: str) -> ControllerSpec:
    """The declaration of controller ``name`` (:func:`resolve_controller`)."""
    return resolve_controller(name)[0]


def controller_source(name: str) -> PluginSource | None:
    """The PluginSource of a plugin controller (None for a built-in)."""
    return resolve_controller(name)[1]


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


__all__ = ["AD_CCM", "CCM", "CONTROLLERS", "CONTROLLER_PLUGINS", "CONTROLLER_SETTINGS",
           "DE_CCM", "LQR", "PREDICTORS", "RCCM", "BuildContext", "ControllerSpec",
           "controller_help", "controller_names", "controller_source", "controller_spec",
           "controllers_where", "resolve_controller"]
