"""A user's controller as a plugin: what its factory receives and how it is declared.

A controller plugin (``--controller mypkg.control:make_pd``, an entry point of group
``decm_mj.controllers``, see :mod:`decm_mj.plugins`) is either

* a :class:`~decm_mj.controllers.registry.ControllerSpec` (the declaration the built-in
  controllers use; its ``builder`` is called with the
  :class:`~decm_mj.controllers.registry.BuildContext`, or with a :class:`ControllerContext`
  when it sets ``user_context=True``), or
* a factory ``factory(context: ControllerContext) -> controller``. Optional attributes of the
  factory declare what it needs and adds: ``uses_metric = True`` (the context carries the
  run's contraction metric), ``uses_learning = True`` (it carries the learned model),
  ``description`` (its words in listings).

The controller has the :class:`decm_mj.types.Controller` protocol (``name``, ``rate``,
``reset``, ``command``). Its summary fields: a method ``summary_fields() -> dict`` called
after the flight (the same declaration the built-ins make through their ControllerSpec).
Its certificate: a controller that declares a contraction rate (``rate``, 1/s, finite) and
returns a Riemann energy in every :class:`~decm_mj.types.ControlOutput` (``energy``) is
checked against Theorem 1's energy bound like the built-ins; with ``rate = nan`` or energies
that are nan the energy fields are null.

Errors from the factory are :class:`~decm_mj.plugins.PluginError` (one line, exit 2):
a factory that raises (an option it rejects included) or returns an object without a
callable ``command``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from decm_mj.params import QuadrotorParams, TaskSpec
from decm_mj.plugins import PluginError


@dataclass(frozen=True)
class ControllerContext:
    """What a user's controller factory is built from (read-only).

    task: the flight's task (start, goal, obstacles, arena); reference: the plan to track
    (``reference.state(t)`` (6,), ``reference.input(t)`` (2,) N, ``t0``, ``t_final`` in s);
    params: the controller's nominal plant parameters (the plant may differ by
    ``--mass-scale`` etc.); control_dt: the control period, s; seed: the flight's seed;
    options: the user's options (``--controller-option KEY=VALUE``, a SPEC's
    ``controller_options`` table); metric: the run's contraction metric when the factory
    declares ``uses_metric``, else None; learned_model: the learned disturbance model when it
    declares ``uses_learning`` (and the run has one), else None; settings: the run's
    settings (a RunSettings).
    """

    task: TaskSpec
    reference: Any
    params: QuadrotorParams
    control_dt: float
    seed: int
    options: Mapping[str, Any] = field(default_factory=dict)
    metric: Any = None
    learned_model: Any = None
    settings: Any = None


def summary_fields(controller, settings) -> dict:
    fields = getattr(controller, "summary_fields", None)
    if not callable(fields):
        return {}
    out = fields()
    if not isinstance(out, Mapping):
        raise PluginError(f"controller {settings.controller!r}: summary_fields() returned "
                          f"{out!r}, not a dict")
    return dict(out)


def controller_context(spec, context) -> ControllerContext:
    """The frozen ControllerContext of a BuildContext (the flight's)."""
    from decm_mj.task_files import resolve_task

    s = context.settings
    task, _ = resolve_task(s.task)
    options = dict(getattr(s, "controller_options", None) or {})
    return ControllerContext(
        task=task, reference=context.reference, params=QuadrotorParams(),
        control_dt=float(s.control_dt), seed=int(s.seed), options=options,
        metric=context.metric if spec.uses_metric else None,
        learned_model=context.learned_model if spec.uses_learning else None, settings=s)


def build_user_controller(spec, factory, context):
    """Call a user's factory with the ControllerContext and check the result."""
    user = controller_context(spec, context)
    try:
        controller = factory(user)
    except Exception as exc:
        options = f" with options {dict(user.options)}" if user.options else ""
        raise PluginError(f"controller {spec.name!r} failed{options}: "
                          f"{type(exc).__name__}: {exc}") from exc
    if not callable(getattr(controller, "command", None)):
        raise PluginError(f"controller {spec.name!r} returned {type(controller).__name__}, "
                          "which has no command(t, x) method")
    for attr, default in (("name", spec.name), ("rate", float("nan"))):
        if not hasattr(controller, attr):
            try:
                setattr(controller, attr, default)
            except AttributeError:
                raise PluginError(f"controller {spec.name!r}: its {attr!r} is missing") from None
    if not hasattr(controller, "reset"):
        raise PluginError(f"controller {spec.name!r} returned {type(controller).__name__}, "
                          "which has no reset(t0, x0, control_dt) method")
    return controller


__all__ = ["ControllerContext", "build_user_controller", "controller_context", "summary_fields"]
