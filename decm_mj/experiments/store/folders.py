"""A store's flight folders: ``DIR/runs/<address[:16]>/``.

Each holds the flight's files (:data:`STORE_FILES`: ``summary.json`` and the error series
``error_series.json`` always, ``rollout.npz`` and ``recording.rrd`` when kept) and ``row.json``
(its row of the results table, :func:`~decm_mj.experiments.store.table.flight_row`),
written last, each file atomically (:func:`decm_mj.fileio.atomic_write`). A flight is
finished exactly when its ``row.json`` exists (:mod:`~decm_mj.experiments.store.resume`).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.flight_files import RECORDING, summary_bytes
from decm_mj.experiments.settings import RunSettings
from decm_mj.experiments.store.address import code_version
from decm_mj.experiments.store.checksums import CHECKED_FILES, CHECKSUMS_KEY, checksums_of
from decm_mj.fileio import atomic_write, json_default

RUNS_DIR = "runs"
#: The captured standard output and error of a flight that flew in a worker process of the
#: local pool (:mod:`~decm_mj.experiments.store.isolated`), when not empty.
LOG_FILES = ("stdout.txt", "stderr.txt")
ROW_FILE = "row.json"
#: The files a stored flight may hold besides its row: a flight's files and its error series.
STORE_FILES = CHECKED_FILES


def flight_folder(address: str) -> str:
    """The folder of a flight, relative to the store: ``runs/<address[:16]>``."""
    return f"{RUNS_DIR}/{address[:16]}"


def flight_dir(out_dir: str | os.PathLike, address: str) -> Path:
    return Path(out_dir) / flight_folder(address)


def store_result(out_dir: str | os.PathLike, index: int, address: str, settings: RunSettings,
                 result: Mapping) -> dict:
    """Write a worker's result (:func:`~decm_mj.experiments.store.worker.fly_job`) into the
    flight's folder (``row.json`` last) and return the flight's row. A result from a worker
    of another code version is refused (its row says why)."""
    from decm_mj.experiments.store.table import flight_row

    folder = flight_folder(address)
    directory = Path(out_dir) / folder
    directory.mkdir(parents=True, exist_ok=True)
    summary, error = result.get("summary"), result.get("error")
    if result.get("code_version") not in (None, code_version()):
        error = (f"the worker's code version {result['code_version'][:12]} differs from the "
                 f"driver's {code_version()[:12]}: install the same decm-mj on every node")
        summary = None
    given = result.get("files") or {}
    files = {n: b for n, b in given.items() if n in STORE_FILES and n != "summary.json"}
    for name, blob in files.items():
        atomic_write(directory / name, blob)
    for name in LOG_FILES:  # the flight's own output (a flight of the local pool)
        if name in given:
            atomic_write(directory / name, given[name])
        elif (directory / name).is_file():  # an earlier attempt's
            (directory / name).unlink()
    if summary is not None:
        summary = {**summary, "recording": f"{folder}/{RECORDING}" if RECORDING in files
                   else None}
        files["summary.json"] = summary_bytes(summary)
        atomic_write(directory / "summary.json", files["summary.json"])
    extra = {"status": result["status"]} if result.get("status") else {}
    row = flight_row(index, address, settings, summary, error, worker=result.get("worker"),
                     flight_wall_time_s=result.get("wall_time_s"), directory=folder, **extra)
    atomic_write(directory / ROW_FILE, json.dumps({**row, CHECKSUMS_KEY: checksums_of(files)},
                                                  default=json_default))
    return row


def stored_summary(out_dir: str | os.PathLike, row: Mapping, log=None) -> dict | None:
    """The ``summary.json`` of a stored flight (its row), or None: a flight that did not fly
    has none; a flown flight whose summary cannot be read (or whose row names a folder
    outside the store) is reported on one line naming the flight and the file (``log``,
    default standard error) and read as None: its reader goes on without it."""
    from decm_mj.experiments.store.paths import OutsideStore, inside

    directory = row.get("directory")
    try:
        path = inside(out_dir, directory, f"the row of flight {row.get('flight')}") / \
            "summary.json"
        if not row.get("flown") and not path.exists():
            return None
        summary = json.loads(path.read_text())
        if not isinstance(summary, dict):
            raise ValueError("not a JSON object")
        return summary
    except (OSError, ValueError) as exc:  # OutsideStore is a ValueError
        reason = exc if isinstance(exc, OutsideStore) else f"{type(exc).__name__}: {exc}"
        line = f"flight {directory}: summary.json cannot be read ({reason}); going on without it"
        if log is None:
            print(line, file=sys.stderr)
        else:
            log(line)
        return None


__all__ = ["LOG_FILES", "ROW_FILE", "RUNS_DIR", "STORE_FILES", "flight_dir", "flight_folder",
           "store_result",
           "stored_summary"]
