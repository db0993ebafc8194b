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

import numpy as np

from decm_mj.params import QuadrotorParams, TaskSpec
from decm_mj.plugins import PluginError, raised_at


@dataclass(frozen=True)
class ControllerContext:
    """What a user's controller factory is built from (read-only).

    task: the flight's task (start, goal, obstacles, arena); reference: the plan to track
    (``reference.sample(t)`` for times (N,) s -> states (N, 6) and inputs (N, 2) N; ``t0``,
    ``t_final`` in s; held at the goal after ``t_final``);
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
    s = context.settings
    task = context.task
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
                          f"{type(exc).__name__}: {exc}{raised_at(exc)}") from exc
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


#: The vector fields of a ControlOutput: (name, length, may be None).
_OUTPUT_VECTORS = (("u", 2, False), ("x_ref", 6, False), ("u_ref", 2, False),
                   ("d_est", 2, True), ("d_learned", 2, True))
_OUTPUT_SCALARS = ("energy", "eeb")
_OUTPUT_FLAGS = ("geodesic_converged", "rre_satisfied", "saturated")


def check_output(out, who: str, t: float) -> None:
    """PluginError naming the field if ``out`` is not a usable ControlOutput: u (2,) and
    x_ref (6,), u_ref (2,) finite; d_est, d_learned (2,) or None; energy, eeb numbers (nan
    allowed); the three flags present (docs/plugins.md, *The controller contract*)."""
    missing = [f for f, _, _ in _OUTPUT_VECTORS if not hasattr(out, f)] + [
        f for f in (*_OUTPUT_SCALARS, *_OUTPUT_FLAGS) if not hasattr(out, f)]
    if missing:
        raise PluginError(f"{who}: command(t, x) at t = {t:g} s returned "
                          f"{type(out).__name__}, not a decm_mj.types.ControlOutput (missing "
                          f"{', '.join(missing)})")
    for field_name, n, optional in _OUTPUT_VECTORS:
        value = getattr(out, field_name)
        if value is None and optional:
            continue
        try:
            v = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            v = np.full(0, np.nan)
        if v.shape != (n,):
            raise PluginError(f"{who}: command(t, x) at t = {t:g} s returned {field_name} of "
                              f"shape {v.shape}, expected ({n},)")
        if not np.all(np.isfinite(v)):
            raise PluginError(f"{who}: command(t, x) at t = {t:g} s returned a non-finite "
                              f"{field_name} {v.tolist()}")
    for field_name in _OUTPUT_SCALARS:
        try:
            float(getattr(out, field_name))
        except (TypeError, ValueError):
            raise PluginError(f"{who}: command(t, x) at t = {t:g} s returned {field_name} "
                              f"{getattr(out, field_name)!r}, not a number") from None


def check_first_sample(controller, who: str, t0: float, x0, control_dt: float) -> None:
    """Run ``reset(t0, x0, control_dt)`` and ``command(t0, x0)`` once on a controller that
    will not fly (a throwaway instance) and check the output (:func:`check_output`): a
    plugin that fails there fails before anything is flown, with its own message, the call
    and where it raised, in one PluginError. A ControllerFailure at the first command is a
    verdict of the flight (controller_failed), not an error here."""
    from decm_mj.types import ControllerFailure

    x0 = np.array(x0, dtype=float)
    try:
        controller.reset(float(t0), x0.copy(), float(control_dt))
    except Exception as exc:
        raise PluginError(f"{who}: reset(t0, x0, control_dt) raised {type(exc).__name__}: "
                          f"{exc}{raised_at(exc)}") from exc
    try:
        out = controller.command(float(t0), x0.copy())
    except ControllerFailure:
        return
    except Exception as exc:
        raise PluginError(f"{who}: its first command(t, x) at t = {t0:g} s raised "
                          f"{type(exc).__name__}: {exc}{raised_at(exc)}") from exc
    check_output(out, who, float(t0))


__all__ = ["ControllerContext", "build_user_controller", "check_first_sample", "check_output",
           "controller_context", "summary_fields"]
