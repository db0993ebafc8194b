"""The results table of a store (a campaign, the paper suite, the demo): one row per
flight, settings columns plus the summary's scalar fields, written as
``DIR/results.parquet`` (pyarrow) and ``DIR/results.csv``.

Columns, in order: ``index`` (the flight's place in the flight list), ``name`` (its
readable name in the store's ``names.json``: the demo's task, the paper's experiment name;
null for a campaign's flights), ``flight`` (its content address), ``status`` (the summary's
verdict, an opaque string; "error" when the flight produced no summary), ``flown`` (it has
a summary), ``error`` (the exception text, if any), ``directory``; then every run setting
(dataclass-valued ones flattened: ``mismatch.mass``); then every summary field that is a
scalar, nested tables flattened with dots (``certificate.held``, ``provenance.plan_key``)
and short lists of scalars indexed (``start_state.0``); the summary's own ``settings``
block is the settings columns already. A column whose values mix strings and numbers is
stored as strings.

:func:`comparable_columns` drops the timing and provenance columns: two executors of the
same campaign give equal tables on the rest, value for value.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from decm_mj.experiments.settings import RunSettings
from decm_mj.fileio import atomic_write, json_default

LEAD_COLUMNS = ("index", "name", "flight", "status", "flown", "error", "directory")
#: Summary keys not copied into the table (the settings columns hold them).
_SKIPPED_SUMMARY_KEYS = ("settings",)
_MAX_LIST = 8


def _scalar(value) -> bool:
    return value is None or isinstance(value, str | bool | int | float)


def flatten(data: Mapping, prefix: str = "") -> dict:
    """Scalars of a nested mapping as {dotted name: value}; lists of at most 8 scalars as
    name.0, name.1, ...; longer lists and other values are left out."""
    out: dict = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        elif isinstance(value, list | tuple):
            if len(value) <= _MAX_LIST and all(_scalar(v) for v in value):
                out.update({f"{name}.{i}": v for i, v in enumerate(value)})
        elif _scalar(value):
            out[name] = value
        elif hasattr(value, "item"):  # a numpy scalar
            out[name] = value.item()
    return out


def settings_columns(settings: RunSettings) -> dict:
    d = settings.to_dict()
    d.pop("progress", None)
    return flatten(d)


def flight_row(index: int, address: str, settings: RunSettings, summary: Mapping | None,
               error: str | None, **extra) -> dict:
    """The row of one flight (see the module docstring); ``extra`` columns come last."""
    row = {"index": index, "flight": address,
           "status": "error" if summary is None else str(summary.get("status")),
           "flown": summary is not None, "error": error, "directory": extra.pop("directory", None)}
    cols = settings_columns(settings)
    row.update(cols)
    if summary is not None:
        body = {k: v for k, v in summary.items() if k not in _SKIPPED_SUMMARY_KEYS}
        for key, value in flatten(body).items():
            if key not in row:
                row[key] = value
    row.update(extra)
    return row


def _is_timing_or_provenance(name: str) -> bool:
    return (name.startswith("provenance.") or "wall_time" in name or "realtime" in name
            or name.endswith("_us") or name in ("worker", "recording", "git_commit",
                                                "hot_path_warmup_s"))


def comparable_columns(names: Iterable[str]) -> list[str]:
    """The columns two executors must agree on (all but timing and provenance)."""
    return [n for n in names if not _is_timing_or_provenance(n)]


def _column_names(rows: Sequence[Mapping]) -> list[str]:
    names = list(LEAD_COLUMNS)
    seen = set(names)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                names.append(key)
    return names


def _column_array(values: list):
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if not present:
        return pa.array(values, type=pa.null())
    if all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else (v if isinstance(v, str) else
                                             json.dumps(v, default=json_default))
                     for v in values], type=pa.string())


def build_table(rows: Sequence[Mapping]):
    """A ``pyarrow.Table`` of the rows (in the given order; missing values are null)."""
    import pyarrow as pa

    names = _column_names(rows)
    return pa.table({n: _column_array([r.get(n) for r in rows]) for n in names})


def write_table(table, out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """Write ``results.parquet`` and ``results.csv`` into ``out_dir`` (atomically)."""
    import io

    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    out = Path(out_dir)
    parquet, csv = out / "results.parquet", out / "results.csv"
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    atomic_write(parquet, buffer.getvalue())
    # CSV cannot hold a null-typed column portably: write those as empty strings
    cols = {n: (table[n].cast(pa.string()) if pa.types.is_null(table[n].type) else table[n])
            for n in table.column_names}
    buffer = io.BytesIO()
    pacsv.write_csv(pa.table(cols), buffer)
    atomic_write(csv, buffer.getvalue())
    return parquet, csv


def read_table(out_dir: str | os.PathLike):
    """``DIR/results.parquet`` as a pyarrow.Table."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out_dir) / "results.parquet")


def finite(values: Iterable) -> list[float]:
    """The finite numbers among ``values`` (None, NaN and non-numbers dropped)."""
    return [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool)
            and math.isfinite(v)]


__all__ = ["LEAD_COLUMNS", "build_table", "comparable_columns", "finite", "flatten",
           "flight_row", "read_table", "settings_columns", "write_table"]
