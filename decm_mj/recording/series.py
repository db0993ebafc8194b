"""A results folder's flights and their logged time series as Arrow tables.

A *results folder* is either a campaign folder (``DIR/results.parquet``, one row per flight,
and ``DIR/runs/<address[:16]>/`` per flight) or a single run folder (``DIR/summary.json``,
with ``rollout.npz`` and ``recording.rrd`` when kept); docs/run-contract.md.

:func:`flight_index` lists the flights: the results table (a campaign) or a one-row table of
the summary's scalar fields (a run folder), with the column ``flight`` (the flight's content
address; a run folder outside a campaign uses its ``row.json``'s address if it has one, else
the folder's name) and ``path`` (the flight's folder, absolute). :func:`select_flights`
filters it with one boolean expression over its columns, e.g. ``status = 'crashed'``
(checked by :mod:`decm_mj.recording.flight_filter`, run by DuckDB without file access).

:func:`timeseries_table` puts the ``rollout.npz`` of every flight that kept one into one wide
table, one row per logged sample per flight (columns :func:`series_columns`), joinable with
``results.parquet`` on ``flight``; :func:`write_timeseries` writes it as
``DIR/timeseries.parquet``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from decm_mj.params import STATE_NAMES
from decm_mj.simulation.rollout import ROLLOUT_FIELDS, Rollout

RESULTS_FILE = "results.parquet"
TIMESERIES_FILE = "timeseries.parquet"
#: The address column of results.parquet (and of every table here).
FLIGHT_COLUMN = "flight"
_VECTOR_NAMES = {6: STATE_NAMES, 2: ("1", "2")}


class FolderError(ValueError):
    """A folder that is neither a campaign folder nor a run folder, or a bad query."""


def series_columns() -> tuple[str, ...]:
    """The columns of the time-series table, in order: ``flight``, ``sample`` (the index
    within the flight's log), ``t`` (s), then each rollout field (docs/run-contract.md),
    vectors as one column per component: ``x_p_x`` .. ``x_phidot``, ``x_ref_*``, ``u_1``,
    ``u_2``, ``u_cmd_*``, ``u_ref_*`` (N), ``energy``, ``d_true_*``, ``d_learned_*``,
    ``d_est_*`` (N), ``eeb`` (N), ``clearance`` (m), ``saturated``, ``geodesic_converged``
    (bool). The geodesic samples are not in the table."""
    cols = [FLIGHT_COLUMN, "sample"]
    for name, tail in ROLLOUT_FIELDS.items():
        cols += [name] if not tail else [f"{name}_{c}" for c in _VECTOR_NAMES[tail[0]]]
    return tuple(cols)


def is_campaign(folder: str | os.PathLike) -> bool:
    return (Path(folder) / RESULTS_FILE).is_file()


def _run_row(folder: Path) -> dict:
    summary = json.loads((folder / "summary.json").read_text())
    address = folder.name
    if (folder / "row.json").is_file():
        address = json.loads((folder / "row.json").read_text()).get(FLIGHT_COLUMN, address)
    row = {FLIGHT_COLUMN: address, "path": str(folder.resolve())}
    row.update({k: v for k, v in summary.items()
                if k not in row and (v is None or isinstance(v, str | bool | int | float))})
    return row


def flight_index(folder: str | os.PathLike) -> pa.Table:
    """The flights of a results folder (see the module docstring). FolderError when the
    folder holds neither ``results.parquet`` nor ``summary.json``."""
    folder = Path(folder)
    if is_campaign(folder):
        table = pq.read_table(folder / RESULTS_FILE)
        if FLIGHT_COLUMN not in table.column_names or "directory" not in table.column_names:
            raise FolderError(f"{folder / RESULTS_FILE} has no {FLIGHT_COLUMN!r} and "
                              "'directory' columns")
        paths = [None if d is None else str((folder / d).resolve())
                 for d in table["directory"].to_pylist()]
        return table.append_column("path", pa.array(paths, pa.string()))
    if (folder / "summary.json").is_file():
        return pa.Table.from_pylist([_run_row(folder)])
    raise FolderError(f"{folder} is neither a campaign folder ({RESULTS_FILE}) nor a run "
                      "folder (summary.json)")


def filter_connection():
    """A DuckDB connection for flight filters: no file system, no network, no extension
    installs or loads (``enable_external_access`` false, the configuration locked, so the
    query cannot turn it back on). Arrow tables registered on it are still readable."""
    import duckdb

    return duckdb.connect(config={"enable_external_access": False,
                                  "autoinstall_known_extensions": False,
                                  "autoload_known_extensions": False,
                                  "lock_configuration": True})


def select_flights(index: pa.Table, where: str | None) -> pa.Table:
    """The rows of ``index`` that satisfy the condition ``where``, one boolean expression over
    the index's columns (e.g. ``status = 'crashed' AND seed < 3``; the grammar:
    :mod:`decm_mj.recording.flight_filter`); all rows for None. The condition is checked
    and rendered by :func:`~decm_mj.recording.flight_filter.parse_filter`, then run by
    DuckDB on a connection without external access (:func:`filter_connection`).
    FolderError naming the condition and the bad token when it is refused, or naming
    DuckDB's complaint (e.g. a string compared with a number)."""
    if where is None or not where.strip():
        return index
    import duckdb

    from decm_mj.recording.flight_filter import FilterError, parse_filter

    try:
        condition = parse_filter(where, index.column_names,
                                 [f.name for f in index.schema if pa.types.is_boolean(f.type)])
    except FilterError as exc:
        raise FolderError(f"bad flight filter {where!r}: {exc}") from None
    con = filter_connection()
    try:
        con.register("flights", index)
        return con.sql(f"SELECT * FROM flights WHERE {condition}").to_arrow_table()
    except duckdb.Error as exc:
        text = " ".join(str(exc).split())  # one line
        raise FolderError(f"bad flight filter {where!r}: {text}") from exc
    finally:
        con.close()


def _rollout_columns(address: str, ro: Rollout) -> dict[str, np.ndarray | list]:
    n = len(ro)
    cols: dict = {FLIGHT_COLUMN: [address] * n, "sample": np.arange(n, dtype=np.int64)}
    for name, tail in ROLLOUT_FIELDS.items():
        values = getattr(ro, name)
        if not tail:
            cols[name] = values
        else:
            for j, c in enumerate(_VECTOR_NAMES[tail[0]]):
                cols[f"{name}_{c}"] = values[:, j]
    return cols


def timeseries_table(folder: str | os.PathLike, where: str | None = None) -> pa.Table:
    """One row per logged sample per flight that kept its ``rollout.npz`` (flights without
    one are left out), columns :func:`series_columns`; ``where`` filters the flights first
    (:func:`select_flights`). Rows are ordered by flight (index order), then time."""
    index = select_flights(flight_index(folder), where)
    schema = pa.schema([(FLIGHT_COLUMN, pa.string()), ("sample", pa.int64())]
                       + [(c, pa.bool_() if c in ("saturated", "geodesic_converged")
                           else pa.float64()) for c in series_columns()[2:]])
    parts = []
    for address, path in zip(index[FLIGHT_COLUMN].to_pylist(), index["path"].to_pylist(),
                             strict=True):
        file = None if path is None else Path(path) / "rollout.npz"
        if file is None or not file.is_file():
            continue
        parts.append(pa.Table.from_pydict(_rollout_columns(address, Rollout.load(file)),
                                          schema=schema))
    if not parts:
        return schema.empty_table()
    return pa.concat_tables(parts)


def write_timeseries(folder: str | os.PathLike, out: str | os.PathLike | None = None,
                     where: str | None = None) -> Path:
    """Write :func:`timeseries_table` as Parquet (default ``DIR/timeseries.parquet``),
    atomically; returns the file."""
    out = Path(folder) / TIMESERIES_FILE if out is None else Path(out)
    table = timeseries_table(folder, where)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


__all__ = ["FLIGHT_COLUMN", "RESULTS_FILE", "TIMESERIES_FILE", "FolderError", "filter_connection",
           "flight_index", "is_campaign", "select_flights", "series_columns",
           "timeseries_table", "write_timeseries"]
