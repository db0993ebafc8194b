"""The disturbance fields a flight can name (``--disturbance NAME``): the built-ins, the
installed ``decm_mj.disturbances`` entry points and ``module:attribute`` factories, through
the one plugin rule of :mod:`decm_mj.plugins`.

A disturbance *factory* is called with the user's options as keyword arguments
(``--disturbance-option KEY=VALUE`` on the command line, a ``disturbance_options`` table in a
campaign SPEC) and returns a field: a callable ``d(t, x) -> (2,)`` (N per rotor, matched),
optionally with ``batch(x)`` and a body-force part ``body(t, x) -> (3,)``
(:mod:`decm_mj.dynamics.body_forces`). A factory with a ``seed`` parameter that the options do
not set gets the flight's seed, so seeded fields follow ``--seed``.

Built-ins: ``paper`` (the paper's field; option ``sign``, which is also ``--disturbance-sign``),
``none``, ``gust`` (:class:`~decm_mj.dynamics.body_forces.GustField`), ``push``
(:class:`~decm_mj.dynamics.body_forces.Push`), ``constant`` (a matched force ``value`` per
rotor). ``--disturbance-scale`` multiplies any field, matched and body parts alike.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from decm_mj.dynamics.body_forces import (
    GustField,
    Push,
    checked_body,
    has_body_force,
    is_matched,
)
from decm_mj.dynamics.disturbance import (
    DEFAULT_SIGN,
    ConstantDisturbance,
    PaperDisturbance,
    ZeroDisturbance,
    checked_value,
)
from decm_mj.plugins import PluginError, PluginSource, Registry, raised_at

#: The paper's field, the default of every flight.
DEFAULT_DISTURBANCE_NAME = "paper"


def paper_field(sign: float = DEFAULT_SIGN) -> PaperDisturbance:
    """The paper's state-dependent field with sign -1 (the authors' code) or +1 (the text)."""
    return PaperDisturbance(float(sign))


def no_field() -> ZeroDisturbance:
    """No disturbance."""
    return ZeroDisturbance()


def gust_field(seed: int = 0, **options) -> GustField:
    """A seeded Dryden-spectrum gust force on the airframe (options: GustField's fields)."""
    if "mean" in options:
        options["mean"] = tuple(options["mean"])
    return GustField(seed=int(seed), **options)


def push_field(**options) -> Push:
    """A force pulse, on the airframe or the rotors (options: Push's fields)."""
    return Push(**options)


def constant_field(value=(0.0, 0.0)) -> ConstantDisturbance:
    """A constant matched force per rotor, N (``value = [d1, d2]``)."""
    v = tuple(float(a) for a in np.atleast_1d(value))
    if len(v) != 2 or not all(math.isfinite(a) for a in v):
        raise ValueError(f"constant disturbance value must be two finite forces, got {value!r}")
    return ConstantDisturbance(v)


DISTURBANCES = Registry("disturbance", {
    "paper": "decm_mj.dynamics.catalog:paper_field",
    "none": "decm_mj.dynamics.catalog:no_field",
    "gust": "decm_mj.dynamics.catalog:gust_field",
    "push": "decm_mj.dynamics.catalog:push_field",
    "constant": "decm_mj.dynamics.catalog:constant_field",
})


@dataclass(frozen=True)
class ScaledField:
    """A field times a positive factor (matched and body parts)."""

    field: object
    scale: float

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(self.field(t, x), dtype=float)

    @property
    def matched(self) -> bool:
        return is_matched(self.field)

    def __getattr__(self, name):
        # ``batch`` and ``body`` exist exactly when the wrapped field has them
        if name in ("batch", "body") and callable(getattr(self.field, name, None)):
            part = getattr(self.field, name)
            return lambda *args: self.scale * np.asarray(part(*args), dtype=float)
        # when the body part acts does not change with its size
        if name == "unmatched_acts" and callable(getattr(self.field, name, None)):
            return self.field.unmatched_acts
        raise AttributeError(name)


def _accepts(factory, name: str) -> bool:
    try:
        parameters = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == name and p.kind is not p.VAR_POSITIONAL for p in parameters)


def make_disturbance(name: str = DEFAULT_DISTURBANCE_NAME, options: Mapping | None = None, *,
                     sign: float = DEFAULT_SIGN, scale: float = 1.0, seed: int = 0
                     ) -> tuple[object, PluginSource]:
    """The field a flight flies against, and its source.

    sign: the paper field's sign (an error for another field unless it is the default);
    scale: factor on the field (> 0; 1 leaves it untouched); seed: passed to a factory that
    takes ``seed`` when the options do not set one. Raises PluginError (a ValueError) naming
    the plugin and the problem: unknown name, import failure, an option the factory rejects,
    a factory that raises or returns no field.
    """
    options = dict(options or {})
    factory, source = DISTURBANCES.resolve(name)
    if name == "paper":
        options.setdefault("sign", sign)
    elif sign != DEFAULT_SIGN:
        raise PluginError(f"--disturbance-sign {sign:g} applies to the paper's field only, not "
                          f"to disturbance {name!r}")
    if not callable(factory):
        raise PluginError(f"disturbance {name!r} is {factory!r}, not a factory returning a field")
    if "seed" not in options and _accepts(factory, "seed") and name != "paper":
        options["seed"] = int(seed)
    try:
        field = factory(**options)
    except TypeError as exc:
        raise PluginError(f"disturbance {name!r} rejected its options {options}: {exc}") from exc
    except Exception as exc:
        raise PluginError(f"disturbance {name!r} failed with options {options}: "
                          f"{type(exc).__name__}: {exc}") from exc
    if not callable(field):
        raise PluginError(f"disturbance {name!r} returned {field!r}, not a field d(t, x)")
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise PluginError(f"disturbance scale must be positive and finite, got {scale!r}")
    if scale != 1.0:
        field = (PaperDisturbance(field.sign, float(scale)) if isinstance(field, PaperDisturbance)
                 else ScaledField(field, float(scale)))
    return field, source


def check_field_at(field, who: str, t: float, x) -> None:
    """Evaluate a field once at (t, x) (s, state (6,)), its body part too, on an instance
    that will not fly: PluginError naming ``who``, the call and the field's own message for
    a field that raises or returns a wrong shape or a non-finite value (a plugin that fails
    there fails before anything is flown)."""
    x = np.array(x, dtype=float)
    for part, check in (("d(t, x)", checked_value), ("body(t, x)", checked_body)):
        if part == "body(t, x)" and not has_body_force(field):
            continue
        try:
            check(field, float(t), x.copy())
        except Exception as exc:
            raise PluginError(f"{who}: {part} at t = {t:g} s: {type(exc).__name__}: {exc}"
                              f"{raised_at(exc)}") from exc


__all__ = ["DEFAULT_DISTURBANCE_NAME", "DISTURBANCES", "ScaledField", "check_field_at",
           "constant_field", "gust_field", "make_disturbance", "no_field", "paper_field",
           "push_field"]
