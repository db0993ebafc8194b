"""The declaration of a run setting (:class:`Setting`) and the kinds of values it takes.

A kind parses the text of a command-line flag (``parse(text, flag)``, a ValueError whose
message names the flag and the text), reads a plain value of a SPEC or a stored
``settings`` block (``from_value(value, label)``: TOML/JSON values, ``"none"`` for None) and
checks a Python value (``check(value, label)``: the value as stored, a ValueError naming the
label and the value), so every entry point of a setting (``decm-mj run``, a campaign SPEC,
:meth:`decm_mj.experiments.settings.RunSettings.from_dict`) shares one rule. The checks are
of the value alone: a name that a registry must resolve (a task, a controller, a field, a
file) is resolved once, by :func:`decm_mj.experiments.resolve.resolve`. ``choices()`` lists
the names a kind takes from the registry that owns them (called when a parser or a message
is built, so a registry that grows is followed).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np


def plain(value) -> str:
    """A number as the user typed it: plain float (never np.float64(...)), ints as ints."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    return repr(float(value)) if isinstance(value, float) or not float(value).is_integer() \
        else str(int(value))


def shown(value) -> str:
    """A value as ``--help`` and the bounds in messages show it: whole floats as integers
    (-1, 0, 1), other numbers as :func:`plain`."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return plain(value)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


class _Kind:
    """What every kind shares: ``from_value`` is ``check`` after reading ``"none"`` as None
    (for a kind that takes None)."""

    takes_none = False

    def from_value(self, value, label: str):
        if self.takes_none and isinstance(value, str) and value.lower() == "none":
            value = None
        return self.check(value, label)


@dataclass(frozen=True)
class Number(_Kind):
    """A finite float in a range: ``lo`` (inclusive unless ``lo_open``) and optional ``hi``
    (exclusive); ``none``: the text "none" / the value None are accepted too; ``owner``:
    the owner's own check of a Python value (value -> float, ValueError), used instead of
    the range so that a rule stated by the module that owns the quantity is stated once."""

    lo: float | None = 0.0
    lo_open: bool = False
    hi: float | None = None
    none: bool = False
    owner: Callable[[object], float] | None = None
    numeric = True

    @property
    def takes_none(self) -> bool:
        return self.none

    def bound(self) -> str:
        if self.lo is None:
            text = "finite"
        elif self.lo == 0 and self.lo_open and self.hi is None:
            text = "positive"
        else:
            text = f"{'>' if self.lo_open else '>='} {shown(self.lo)}"
        if self.hi is not None:
            text += f" and < {shown(self.hi)}"
        return f"none or {text}" if self.none else text

    def _ok(self, v: float) -> bool:
        return (math.isfinite(v) and (self.lo is None or (v > self.lo if self.lo_open
                                                          else v >= self.lo))
                and (self.hi is None or v < self.hi))

    def choices(self):
        return None

    def parse(self, text: str, flag: str):
        if self.none and text.lower() == "none":
            return None
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{flag} must be a number, got {text!r}") from None
        if not self._ok(value):
            raise ValueError(f"{flag} must be {self.bound()}, got {text}")
        return value

    def check(self, value, label: str):
        if value is None and self.none:
            return None
        if self.owner is not None:
            return self.owner(float(value) if _is_number(value) else value)
        if not _is_number(value):
            raise ValueError(f"{label} must be a number, got {value!r}")
        if not self._ok(float(value)):
            raise ValueError(f"{label} must be {self.bound()}, got {plain(value)}")
        return float(value)


@dataclass(frozen=True)
class Integer(_Kind):
    """A whole number (any sign, or at least ``lo``)."""

    lo: int | None = None
    numeric = True

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"{flag} must be a whole number, got {text!r}") from None
        return self.check(value, flag, shown_as=text)

    def check(self, value, label: str, shown_as: str | None = None) -> int:
        if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{label} must be a whole number, got {value!r}")
        if self.lo is not None and value < self.lo:
            raise ValueError(f"{label} must be at least {self.lo}, got "
                             f"{value if shown_as is None else shown_as}")
        return int(value)


@dataclass(frozen=True)
class Choice(_Kind):
    """One of the names a registry owns (``names()``); ``what`` names the thing in messages
    ("task": "unknown task 'x'; valid tasks: ..."); ``listed``: the CLI gives argparse the
    choices (a short list), else it checks the text itself."""

    names: Callable[[], tuple[str, ...]]
    what: str
    listed: bool = True
    numeric = False

    def choices(self):
        return tuple(self.names())

    def parse(self, text: str, flag: str) -> str:
        return self.check(text, flag)

    def check(self, value, label: str) -> str:
        if not isinstance(value, str) or value not in self.names():
            raise ValueError(f"unknown {self.what} {value!r}; valid {self.what}s: "
                             f"{', '.join(self.names())}")
        return value


@dataclass(frozen=True)
class Preset(_Kind):
    """A named preset that sets several other run settings (``expands``, field names):
    ``values(name) -> {field: value}``; None = no preset. Given together with a non-default
    value of a field it sets, it is refused (one of the two would be silently lost)."""

    names: Callable[[], tuple[str, ...]]
    values: Callable[[str], dict]
    expands: tuple[str, ...]
    what: str
    numeric = False
    takes_none = True

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> str | None:
        return None if text.lower() == "none" else self.check(text, flag)

    def check(self, value, label: str) -> str | None:
        if value is None:
            return None
        if not isinstance(value, str) or value not in self.names():
            raise ValueError(f"unknown {self.what} {value!r}; valid: {', '.join(self.names())}")
        return value


@dataclass(frozen=True)
class NameOrPath(_Kind):
    """A name of a registry (``names()``) or the path of a file (the name is resolved, and
    an unknown one refused, by :func:`decm_mj.experiments.resolve.resolve`)."""

    names: Callable[[], tuple[str, ...]]
    numeric = False

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> str:
        return text

    def check(self, value, label: str) -> str:
        if not isinstance(value, str):
            raise ValueError(f"{label} must be a name or a path, got {value!r}")
        return value


@dataclass(frozen=True)
class Plugin(_Kind):
    """A plugin name (:mod:`decm_mj.plugins`): a built-in of ``names()``, an installed entry
    point or ``module:attribute`` (or what else the owner accepts); loaded, and a name that
    cannot be refused (PluginError), by :func:`decm_mj.experiments.resolve.resolve`."""

    names: Callable[[], tuple[str, ...]]
    what: str
    numeric = False

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> str:
        return self.check(text, flag)

    def check(self, value, label: str) -> str:
        if not isinstance(value, str) or not value:
            raise ValueError(f"{label} must be a name or module:attribute, got {value!r}")
        return value


class FrozenOptions(dict):
    """A plugin's options: a read-only, hashable dict (str keys; JSON-like values)."""

    def _readonly(self, *args, **kwargs):
        raise TypeError("plugin options are read-only")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _readonly

    def __hash__(self) -> int:  # settings are frozen dataclasses: hashable values
        return hash(repr(sorted(self.items(), key=lambda kv: kv[0])))

    def __reduce__(self):  # pickled to the workers as a plain mapping
        return (FrozenOptions, (dict(self),))


def _option_value(text: str):
    """The value of ``KEY=VALUE``: a TOML value (number, true/false, [list], "string") or,
    when it is not one, the text as a string."""
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


@dataclass(frozen=True)
class Options(_Kind):
    """A plugin's options: ``KEY=VALUE`` flags (repeatable; VALUE read as a TOML value, else
    a string), a SPEC table, or a mapping; stored as :class:`FrozenOptions`."""

    numeric = False
    repeated = True

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> tuple[str, object]:
        key, sep, value = text.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{flag} takes KEY=VALUE, got {text!r}")
        return key, _option_value(value.strip())

    def check(self, value, label: str) -> FrozenOptions:
        if value is None:
            return FrozenOptions()
        if isinstance(value, (list, tuple)):  # the (key, value) pairs of repeated flags
            value = dict(value)
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            raise ValueError(f"{label} must be a table of KEY = VALUE, got {value!r}")
        return FrozenOptions(value)


@dataclass(frozen=True)
class Margin(_Kind):
    """The planner's clearance: one of ``words`` or a distance in metres >= 0."""

    words: tuple[str, ...] = ("body", "paper")
    numeric = True

    def choices(self):
        return None

    def _message(self, label: str, shown: str) -> str:
        return (f"{label} accepts {', '.join(self.words)} or a distance in metres >= 0, "
                f"got {shown}")

    def parse(self, text: str, flag: str) -> str | float:
        if text in self.words:
            return text
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(self._message(flag, repr(text)))
        return value

    def check(self, value, label: str) -> str | float:
        if isinstance(value, str) and value in self.words:
            return value
        if not (_is_number(value) and math.isfinite(value) and value >= 0):
            raise ValueError(self._message(label, repr(value)))
        return float(value)


@dataclass(frozen=True)
class Sign(_Kind):
    """-1 or 1 (a float)."""

    numeric = True

    def choices(self):
        return None

    def parse(self, text: str, flag: str) -> float:
        try:
            return self.check(float(text), flag)
        except ValueError:
            raise ValueError(f"{flag} must be -1 or 1, got {text!r}") from None

    def check(self, value, label: str) -> float:
        if not (_is_number(value) and value in (-1.0, 1.0)):
            raise ValueError(f"{label} must be -1 or 1, got {value!r}")
        return float(value)


@dataclass(frozen=True)
class StateStd(_Kind):
    """A std of the state: one value or ``size`` values, each finite and >= 0 (None: none);
    on the command line comma-separated."""

    size: int = 6
    numeric = True
    takes_none = True

    def choices(self):
        return None

    def parse(self, text: str, flag: str):
        if text.lower() == "none":
            return None
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            raise ValueError(f"{flag} must be numbers, got {text!r}") from None
        if len(values) not in (1, self.size):
            raise ValueError(f"{flag} takes one value or {self.size}, got {text!r}")
        if not all(math.isfinite(v) and v >= 0 for v in values):
            raise ValueError(f"{flag} std must be >= 0 and finite, got {text!r}")
        return values[0] if len(values) == 1 else tuple(values)

    def check(self, value, label: str):
        if value is None:
            return None
        try:
            std = np.atleast_1d(np.asarray(value, dtype=float))
        except (TypeError, ValueError):
            std = np.full(1, np.nan)
        if std.shape not in ((1,), (self.size,)) or not (np.all(np.isfinite(std))
                                                          and np.all(std >= 0)):
            raise ValueError(f"{label} std must be one value or {self.size} values, each "
                             f">= 0 and finite, got {value!r}")
        if np.ndim(value) == 0:
            return float(value)
        return tuple(float(v) for v in np.ravel(value))


@dataclass(frozen=True)
class Part:
    """One flag of a composite setting: the field of the composite value it sets."""

    field: str
    flag: str
    help: str
    kind: Number = Number(lo=0.0, lo_open=True)
    default: float = 1.0
    metavar: str = "F"


@dataclass(frozen=True)
class Composite(_Kind):
    """A setting whose value is built from several flags (``parts``): ``build(**values)``
    is the value (None for the nominal one), ``cls`` its type."""

    cls: type
    parts: tuple[Part, ...]
    build: Callable[..., object]
    numeric = True
    takes_none = True

    def choices(self):
        return None

    def from_value(self, value, label: str):
        """A table of the composite's fields (``{mass = 1.2}``, numbers as floats) or
        ``"none"``; ValueError naming an unknown field."""
        if isinstance(value, Mapping):
            import dataclasses

            names = {f.name for f in dataclasses.fields(self.cls)}
            unknown = sorted(set(value) - names)
            if unknown:
                raise ValueError(f"unknown field {unknown[0]!r} of {label} (valid: "
                                 f"{', '.join(sorted(names))})")
            try:
                value = self.cls(**{k: float(v) if _is_number(v) else v
                                    for k, v in value.items()})
            except TypeError as exc:
                raise ValueError(f"{label}: {exc}") from None
        return super().from_value(value, label)

    def check(self, value, label: str):
        if value is not None and not isinstance(value, self.cls):
            raise ValueError(f"{label} must be a {self.cls.__name__}, got {value!r}")
        return value


@dataclass(frozen=True)
class Setting:
    """The declaration of one :class:`RunSettings` field (its dataclass metadata).

    help: the ``--help`` text without the default (``{choices}`` is replaced by the kind's
    names); unit: its unit ("s", "ms", "m", "N", "rad/s", "-" for none, ...); kind: how it
    is parsed and checked; label: the words naming it in messages of the Python API;
    meaning: its glossary entry in docs/run-contract.md (summary.json); summary_key: the
    summary field that states it (default its name); null: when that field is null besides
    the controllers it does not apply to; metavar: the flag's placeholder; default_text:
    how ``--help`` shows the default (default: the value); output: not a run setting but how
    the run is shown (no SPEC key, no glossary row, its flag declared with the output flags);
    group: the ``decm-mj run --help`` group its flag is listed in (a key of
    :data:`decm_mj.experiments.settings.RUN_GROUPS`).
    """

    help: str
    unit: str
    kind: object
    label: str
    meaning: str = ""
    summary_key: str | None = None
    null: str = ""
    metavar: str | None = None
    default_text: str | None = None
    output: bool = False
    group: str = ""


__all__ = ["Choice", "Composite", "FrozenOptions", "Integer", "Margin", "NameOrPath", "Number",
           "Options", "Part", "Plugin", "Preset", "Setting", "Sign", "StateStd", "plain",
           "shown"]
