"""The recordings of a results folder as one Rerun dataset, served and queried locally.

:func:`serve_recordings` starts Rerun's own catalog server (``rerun.server.Server``, the
``rerun-sdk[catalog]`` extra) on the loopback interface only, with one dataset whose
segments are the ``recording.rrd`` files of the folder's flights (a campaign folder or a
run folder, :mod:`decm_mj.recording.series`); the Rerun viewer can open its URL.
:func:`query_recordings` serves the folder, runs one query and returns an Arrow table:

- ``entity``: an entity path or path expression (``/energy/E``, ``/energy/**``);
- ``component``: keep the data columns of this component only (default
  ``Scalars:scalars``; None keeps every component of the entity);
- ``time_range``: (t0, t1) s on the ``sim_time`` timeline, both ends included;
- ``where``: one boolean expression over the results table's columns
  (``status = 'crashed'``), see :func:`decm_mj.recording.series.select_flights`.

The result has one row per logged time per recording: ``flight`` (the address, joinable
with ``results.parquet``), ``t`` (s), ``sim_time`` (duration, ns), and the selected data
columns, named ``<entity>:<component>`` as in Rerun (e.g. ``/energy/E:Scalars:scalars``, a
list of scalars per row). Rows where all selected columns are empty are dropped.
"""

from __future__ import annotations

import contextlib
import datetime
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

import pyarrow as pa
import pyarrow.compute as pc

from decm_mj.recording.series import FLIGHT_COLUMN, FolderError, flight_index, select_flights

TIMELINE = "sim_time"
DATASET_NAME = "flights"
LOOPBACK = "127.0.0.1"
DEFAULT_COMPONENT = "Scalars:scalars"


@dataclass(frozen=True)
class ServedRecordings:
    """A running catalog server with the folder's recordings: ``url`` (rerun+http://...),
    ``dataset`` (a ``rerun.catalog.DatasetEntry``), ``segments`` {segment id: flight
    address}, ``index`` the selected flights' table (:func:`flight_index`)."""

    url: str
    dataset: object
    segments: dict[str, str]
    index: pa.Table


def recording_files(index: pa.Table) -> dict[str, Path]:
    """{flight address: recording.rrd} of the flights in ``index`` that kept a recording."""
    found = {}
    for address, path in zip(index[FLIGHT_COLUMN].to_pylist(), index["path"].to_pylist(),
                             strict=True):
        if path is not None and (Path(path) / "recording.rrd").is_file():
            found[address] = Path(path) / "recording.rrd"
    return found


def _segment_flights(dataset, files: dict[str, Path]) -> dict[str, str]:
    by_file = {str(p.resolve()): a for a, p in files.items()}
    table = dataset.segment_table().select("rerun_segment_id", "rerun_storage_urls")
    segments = {}
    for row in table.to_arrow_table().to_pylist():
        for url in row["rerun_storage_urls"]:
            file = str(Path(unquote(urlparse(url).path)).resolve())
            if file in by_file:
                segments[row["rerun_segment_id"]] = by_file[file]
    return segments


@contextlib.contextmanager
def serve_recordings(folder: str | os.PathLike, where: str | None = None,
                     port: int | None = None) -> Iterator[ServedRecordings]:
    """Serve the recordings of the folder's flights (filtered by ``where``) as the dataset
    ``flights`` on 127.0.0.1 (``port``: None = any free port); the server stops on exit.
    FolderError when no selected flight has a recording."""
    import rerun as rr

    index = select_flights(flight_index(folder), where)
    files = recording_files(index)
    if not files:
        raise FolderError(f"no recording.rrd among the {index.num_rows} selected flight(s) of "
                          f"{folder} (fly with --record all, or --record failed)")
    with rr.server.Server(host=LOOPBACK, port=port,
                          datasets={DATASET_NAME: [str(p) for p in files.values()]}) as server:
        dataset = server.client().get_dataset(DATASET_NAME)
        segments = _segment_flights(dataset, files)
        if len(segments) != len(files):
            raise FolderError(f"the server registered {len(segments)} of {len(files)} "
                              "recordings")
        yield ServedRecordings(server.url(), dataset, segments, index)


def _check_time_range(time_range) -> tuple[float, float] | None:
    if time_range is None:
        return None
    t0, t1 = (float(v) for v in time_range)
    if not t0 <= t1:
        raise FolderError(f"time range must have t0 <= t1, got {time_range!r}")
    return t0, t1


def query_served(served: ServedRecordings, entity: str | Sequence[str],
                 component: str | None = DEFAULT_COMPONENT,
                 time_range: tuple[float, float] | None = None) -> pa.Table:
    """Run one query on a served dataset (see the module docstring)."""
    from datafusion import col, lit

    window = _check_time_range(time_range)
    exprs = [entity] if isinstance(entity, str) else list(entity)
    reader = (served.dataset.filter_segments(list(served.segments))
              .filter_contents(exprs).reader(index=TIMELINE))
    if window is not None:
        lo, hi = (datetime.timedelta(seconds=v) for v in window)
        reader = reader.filter((col(TIMELINE) >= lit(lo)) & (col(TIMELINE) <= lit(hi)))
    table = reader.to_arrow_table()
    data = [f.name for f in table.schema
            if (f.metadata or {}).get(b"rerun:kind") == b"data"
            and (f.metadata or {}).get(b"rerun:is_static") != b"true"
            and (component is None or f.name.endswith(f":{component}"))]
    if not data:
        raise FolderError(f"no {component or 'data'} columns for {exprs} on {TIMELINE!r}")
    table = table.filter(pc.is_valid(table[TIMELINE]))
    keep = pc.is_valid(table[data[0]])
    for name in data[1:]:
        keep = pc.or_(keep, pc.is_valid(table[name]))
    table = table.filter(keep)
    flights = pa.array([served.segments[s] for s in table["rerun_segment_id"].to_pylist()],
                       pa.string())
    seconds = pc.divide(pc.cast(pc.cast(table[TIMELINE], pa.int64()), pa.float64()), 1e9)
    out = pa.table({FLIGHT_COLUMN: flights, "t": seconds, TIMELINE: table[TIMELINE],
                    **{name: table[name] for name in data}})
    return out.sort_by([(FLIGHT_COLUMN, "ascending"), ("t", "ascending")])


def query_recordings(folder: str | os.PathLike, entity: str | Sequence[str],
                     component: str | None = DEFAULT_COMPONENT, *,
                     time_range: tuple[float, float] | None = None,
                     where: str | None = None) -> pa.Table:
    """Serve the folder's recordings, run one query, stop the server (module docstring)."""
    with serve_recordings(folder, where) as served:
        return query_served(served, entity, component, time_range)


__all__ = ["DATASET_NAME", "DEFAULT_COMPONENT", "LOOPBACK", "ServedRecordings",
           "query_recordings", "query_served", "recording_files", "serve_recordings"]
