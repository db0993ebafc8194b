"""A campaign's SPEC: a TOML file (or the same dict) expanded into the list of its flights.

Tables (every key of ``base``, ``grid`` and ``random`` is the name of a run setting, a
:class:`RunSettings` field, as in the manifest's ``settings`` block; ``progress`` is an output
field, set by the engine, not a setting):

* ``[base]``: settings shared by every flight (``key = value``);
* ``[grid]``: axes, each a list of values (or ``{range = [start, stop]}`` for the integers
  start..stop-1); the campaign is their cartesian product, in the order the axes are
  written (the last axis varies fastest);
* ``[random]`` (optional): ``samples`` (draws per grid point, default 1) and
  ``sampling_seed`` (the seed of the draws, required), then per setting either ``[lo, hi]``
  (a float setting: uniform in [lo, hi]; an integer setting: uniform on lo..hi inclusive;
  ``seed`` is drawn without replacement, so every flight's seed is distinct) or
  ``{choice = [v1, v2, ...]}``; ``shared_across = ["controller"]`` gives the flights that
  differ only in those grid axes the same draws (controllers compared on the same random
  starts). Each setting is drawn from its own stream (``sampling_seed`` and the setting's
  name), sample-major over the grid points, so a SPEC with fewer samples draws a prefix of
  the same values;
* optional top-level ``name`` and ``description`` (strings).

Each value is read by its setting's kind, as every other entry point reads it
(:func:`decm_mj.experiments.settings.read_value`). TOML has no null: the string ``"none"``
means None for a setting that accepts None (``filter_kf``, ``duration``, ``mismatch``,
``measurement_noise``, ``assumed_delay_ms``). A composite setting (``mismatch``) takes an
inline table of its fields, e.g. ``{mass = 1.2}``.

Everything is checked before any flight: an unknown key or table, a value of the wrong
kind, an empty grid or axis, a key given twice, a value given twice in one axis (or one
``choice`` list, or ``shared_across``), a campaign larger than ``max_runs`` (computed from
the axes' sizes before any axis is built), and each flight, resolved
(:func:`decm_mj.experiments.resolve.resolve`: an unknown task or controller, a setting that
does not apply to its controller, a field's rejected option). A problem raises
:class:`SpecError` (a ValueError) whose one-line message names it.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decm_mj.experiments.resolve import Flight, resolve
from decm_mj.experiments.setting_kinds import Integer, Number
from decm_mj.experiments.settings import RunSettings, declaration, read_value, setting_names

#: Default upper bound on the number of flights of one campaign (``--max-runs``).
DEFAULT_MAX_RUNS = 10_000
#: RunSettings fields a SPEC may not set: the output ones (the engine sets them).
ENGINE_FIELDS = setting_names(output=True)
_TOP_KEYS = ("base", "grid", "random", "name", "description")
_RANDOM_KEYS = ("samples", "sampling_seed", "shared_across")


class SpecError(ValueError):
    """A SPEC that cannot be run; the message is one line naming the problem."""


@dataclass(frozen=True)
class Campaign:
    """An expanded SPEC: ``flights`` in campaign order (their settings), ``resolved`` the
    same flights resolved, ``axes`` the names of the grid and random settings (the columns
    that vary), ``spec`` the parsed SPEC (a plain dict)."""

    name: str
    description: str
    flights: tuple[RunSettings, ...]
    axes: tuple[str, ...]
    spec: dict
    resolved: tuple[Flight, ...] = ()

    def __len__(self) -> int:
        return len(self.flights)


#: The SPEC keys: one per run setting (the output ones excepted).
SPEC_KEYS = setting_names()


def convert_value(key: str, value, where: str):
    """A TOML value read by the kind of setting ``key`` (SpecError when it cannot be)."""
    try:
        return read_value(key, value)
    except ValueError as exc:
        raise SpecError(f"{where}: {exc}") from None


def _check_key(key: str, table: str) -> None:
    if key in ENGINE_FIELDS:
        raise SpecError(f"[{table}] {key}: set by the campaign engine, not a SPEC setting")
    if key not in SPEC_KEYS:
        raise SpecError(f"[{table}] unknown setting {key!r}; valid: "
                        f"{', '.join(sorted(SPEC_KEYS))}")


def _range_bounds(where: str, raw) -> tuple[int, int] | None:
    """(start, stop) of a ``{range = [start, stop]}`` axis, None for a list (SpecError for
    anything else)."""
    if isinstance(raw, Mapping):
        if set(raw) != {"range"}:
            raise SpecError(f"{where}: an axis is a list or {{range = [start, stop]}}, "
                            f"got {raw!r}")
        bounds = raw["range"]
        if not (isinstance(bounds, list) and len(bounds) == 2
                and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)):
            raise SpecError(f"{where}: range must be [start, stop] integers, got {bounds!r}")
        return bounds[0], bounds[1]
    if not isinstance(raw, list):
        raise SpecError(f"{where}: an axis must be a list of values, got {raw!r}")
    return None


def _axis_size(key: str, raw) -> int:
    """The number of values of a grid axis, from its SPEC entry (nothing is built)."""
    where = f"[grid] {key}"
    bounds = _range_bounds(where, raw)
    size = len(raw) if bounds is None else max(0, bounds[1] - bounds[0])
    if size == 0:
        raise SpecError(f"{where}: empty axis (the grid would have no flights)")
    return size


def _canonical(value) -> str:
    """A key equal for equal setting values (an options table in any key order)."""
    return json.dumps(value, sort_keys=True, default=repr)


def _refuse_duplicates(where: str, values: list) -> None:
    seen: dict[str, int] = {}
    for i, v in enumerate(values):
        j = seen.setdefault(_canonical(v), i)
        if j != i:
            raise SpecError(f"{where}: the value {v!r} is given twice ({where}[{j}] and "
                            f"[{i}]); each would fly the same flights")


def _axis_values(key: str, raw) -> list:
    """The values of a grid axis (call :func:`_axis_size` first: a range's size is checked
    before it is built)."""
    where = f"[grid] {key}"
    bounds = _range_bounds(where, raw)
    if bounds is not None:
        raw = list(range(*bounds))
    values = [convert_value(key, v, f"{where}[{i}]") for i, v in enumerate(raw)]
    if bounds is None:
        _refuse_duplicates(where, values)
    return values


def _ints(lo: int, hi: int, distinct: bool):
    """Integers uniform on lo..hi drawn one at a time (so the first m of n draws do not depend
    on n); ``distinct`` rejects repeats (every flight's seed differs)."""
    def draw(rng, n):
        out, seen = [], set()
        while len(out) < n:
            v = int(rng.integers(lo, hi + 1))
            if distinct and v in seen:
                continue
            seen.add(v)
            out.append(v)
        return out
    return draw


def _choice(values: list):
    """One of ``values`` per draw, uniformly (drawn one at a time, like :func:`_ints`)."""
    index = _ints(0, len(values) - 1, False)
    return lambda rng, n: [values[i] for i in index(rng, n)]


def _samples(table: dict) -> int:
    samples = table.get("samples", 1)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise SpecError(f"[random] samples must be a positive integer, got {samples!r}")
    return samples


def _random_draws(table: dict, n_points: int) -> tuple[int, dict]:
    """(samples, {seed, shared, draws {key: fn(rng, count) -> list of values}}) of the
    [random] table; n_points bounds the number of distinct draws (for the seed check)."""
    samples = _samples(table)
    seed = table.get("sampling_seed")
    shared = table.get("shared_across", [])
    if not (isinstance(shared, list) and all(isinstance(a, str) for a in shared)):
        raise SpecError(f"[random] shared_across must be a list of grid axis names, "
                        f"got {shared!r}")
    _refuse_duplicates("[random] shared_across", shared)
    keys = [k for k in table if k not in _RANDOM_KEYS]
    if keys and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise SpecError(f"[random] sampling_seed must be an integer (the seed of the draws), "
                        f"got {seed!r}")
    draws = {}
    for key in keys:
        _check_key(key, "random")
        raw, where = table[key], f"[random] {key}"
        kind = declaration(key).kind
        if isinstance(raw, Mapping):
            if set(raw) != {"choice"} or not isinstance(raw["choice"], list) or not raw["choice"]:
                raise SpecError(f"{where}: expected [lo, hi] or {{choice = [...]}}, got {raw!r}")
            values = [convert_value(key, v, f"{where}.choice[{i}]")
                      for i, v in enumerate(raw["choice"])]
            _refuse_duplicates(f"{where}.choice", values)
            draws[key] = _choice(values)
            continue
        if not (isinstance(raw, list) and len(raw) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in raw)):
            raise SpecError(f"{where}: a range is [lo, hi] (numbers), got {raw!r}")
        lo, hi = raw
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise SpecError(f"{where}: need finite lo <= hi, got {raw!r}")
        if isinstance(kind, Integer):
            if not (isinstance(lo, int) and isinstance(hi, int)):
                raise SpecError(f"{where}: {key} is an integer setting; bounds must be "
                                f"integers, got {raw!r}")
            if key == "seed" and hi - lo + 1 < samples * n_points:
                raise SpecError(f"{where}: {samples * n_points} distinct seeds need a range of "
                                f"at least that many integers, got {raw!r}")
            draws[key] = _ints(lo, hi, key == "seed")
        elif isinstance(kind, Number):
            draws[key] = (lambda a, b: lambda rng, n: [
                float(v) for v in rng.uniform(a, b, n)])(float(lo), float(hi))
        else:
            raise SpecError(f"{where}: {key} takes {{choice = [...]}}, not a range")
    return samples, {"seed": seed, "shared": shared, "draws": draws}


def read_spec(spec: str | os.PathLike | Mapping) -> dict:
    """The SPEC as a dict: a mapping is copied, a path is read as TOML (SpecError when it is
    unreadable or not TOML)."""
    if isinstance(spec, Mapping):
        return {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in spec.items()}
    path = Path(spec)
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read SPEC {path}: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # a key or table given twice: show the line, so the message names it
        found = re.search(r"at line (\d+)", str(exc))
        lines = text.splitlines()
        shown = ""
        if found and 0 < int(found.group(1)) <= len(lines):
            shown = f": {lines[int(found.group(1)) - 1].strip()[:80]!r}"
        raise SpecError(f"SPEC {path} is not valid TOML: {exc}{shown}") from None


def _tables(data: dict) -> dict[str, dict]:
    """The SPEC's top level checked: known entries, string name and description, and the
    [base], [grid] and [random] tables (empty when absent)."""
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise SpecError(f"unknown SPEC entry {unknown[0]!r}; valid: {', '.join(_TOP_KEYS)}")
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise SpecError(f"{key} must be a string, got {data[key]!r}")
    tables = {}
    for table in ("base", "grid", "random"):
        value = data.get(table, {})
        if not isinstance(value, Mapping):
            raise SpecError(f"[{table}] must be a table, got {value!r}")
        tables[table] = dict(value)
    for a, b in (("base", "grid"), ("base", "random"), ("grid", "random")):
        both = sorted(set(tables[a]) & set(tables[b]) - set(_RANDOM_KEYS))
        if both:
            raise SpecError(f"setting {both[0]!r} is given in both [{a}] and [{b}]")
    return tables


def _size(tables: dict, max_runs: int) -> tuple[int, int]:
    """(grid points, samples per point), from the axes' sizes before any axis is built;
    SpecError for an empty grid or a campaign larger than ``max_runs``."""
    sizes = {}
    for key, raw in tables["grid"].items():
        _check_key(key, "grid")
        sizes[key] = _axis_size(key, raw)
    if not sizes and not [k for k in tables["random"] if k not in _RANDOM_KEYS]:
        raise SpecError("empty grid: [grid] has no axes (and [random] none either)")
    n_points, samples = math.prod(sizes.values()), _samples(tables["random"])
    if n_points * samples > max_runs:
        axes = " x ".join([f"{k} {n}" for k, n in sizes.items()]
                          + ([f"{samples} samples"] if samples > 1 else []))
        raise SpecError(f"campaign has {n_points * samples} flights, more than --max-runs "
                        f"{max_runs} ({axes})")
    return n_points, samples


def _points(grid: dict[str, list], n_points: int) -> list[dict]:
    """The grid's points in written order, the last axis fastest."""
    keys, points = list(grid), []
    for p in range(n_points):
        point, rem = {}, p
        for key in reversed(keys):
            values = grid[key]
            point[key] = values[rem % len(values)]
            rem //= len(values)
        points.append({k: point[k] for k in keys})
    return points


def _draws(random: dict, points: list[dict], samples: int) -> tuple[list[int], dict]:
    """(each point's rank among the points that differ outside the shared axes, {setting:
    its drawn values}). The draws are indexed sample-major over those ranks, so the flights
    that differ only in a shared axis get the same draws, and a SPEC with fewer samples
    draws a prefix of the same values."""
    own = [tuple(repr(v) for k, v in pt.items() if k not in random["shared"]) for pt in points]
    ranks = {key: r for r, key in enumerate(dict.fromkeys(own))}
    n_draws = len(ranks) * samples
    drawn = {k: fn(np.random.default_rng([random["seed"], zlib.crc32(k.encode())]), n_draws)
             for k, fn in sorted(random["draws"].items())}
    return [ranks[o] for o in own], drawn


def expand(spec: str | os.PathLike | Mapping, *, max_runs: int = DEFAULT_MAX_RUNS) -> Campaign:
    """Validate a SPEC (path or dict) and expand it into its flights, each resolved (see the
    module doc)."""
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
        raise SpecError(f"max_runs must be a positive integer, got {max_runs!r}")
    data = read_spec(spec)
    tables = _tables(data)
    base = {}
    for key, value in tables["base"].items():
        _check_key(key, "base")
        base[key] = convert_value(key, value, f"[base] {key}")
    n_points, samples = _size(tables, max_runs)
    grid = {key: _axis_values(key, raw) for key, raw in tables["grid"].items()}
    samples, random = _random_draws(tables["random"], n_points)
    unknown_shared = sorted(set(random["shared"]) - set(grid))
    if unknown_shared:
        raise SpecError(f"[random] shared_across: {unknown_shared[0]!r} is not a grid axis")
    points = _points(grid, n_points)
    ranks, drawn = _draws(random, points, samples)
    flights = []
    for i in range(n_points * samples):
        p, j = divmod(i, samples)
        u = j * (max(ranks) + 1 if ranks else 1) + ranks[p]
        kw = {**base, **points[p], **{k: v[u] for k, v in drawn.items()}}
        try:  # every flight resolved once: its errors now, one line, before any flight
            flights.append(resolve(RunSettings(**kw)))
        except (TypeError, ValueError) as exc:
            shown = ", ".join(f"{k}={kw[k]!r}" for k in (*grid, *drawn))
            raise SpecError(f"flight {i} ({shown}): {exc}") from None
    return Campaign(name=data.get("name", "campaign"), description=data.get("description", ""),
                    flights=tuple(f.settings for f in flights), axes=(*grid, *sorted(drawn)),
                    spec=data, resolved=tuple(flights))


__all__ = ["DEFAULT_MAX_RUNS", "SPEC_KEYS", "Campaign", "SpecError", "convert_value", "expand",
           "read_spec"]
