"""The checksums a stored flight's ``row.json`` records, and their check on resume.

``row.json`` holds ``"sha256": {file name: hex SHA-256}`` of the flight's files
(``summary.json``, ``error_series.json``, and ``rollout.npz`` / ``recording.rrd`` when
kept: :data:`CHECKED_FILES`), computed by the
driver from the bytes it wrote (:func:`checksums_of`). On resume
(:mod:`~decm_mj.experiments.store.resume`) each finished flight's files are hashed and
compared (:func:`verify_flight`): a missing or changed file (a truncated rollout, a
recording edited by hand) makes the flight fly again, with one line naming the flight and
the file. A row written before the checksums existed is checked once by loading its files
(:func:`load_check`: the summary parsed, every array of the rollout read, the recording's
header), then given its checksums (:func:`adopt`). The checksums are not a column of the
results table.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

from decm_mj.experiments.error_series import ERROR_SERIES
from decm_mj.experiments.outputs import FLIGHT_FILES
from decm_mj.experiments.store.paths import inside
from decm_mj.fileio import atomic_write, json_default

#: The key of a row.json holding its files' checksums.
CHECKSUMS_KEY = "sha256"
#: The files of a stored flight that checksums cover: a flight folder's files and the
#: downsampled error series every stored flight keeps.
CHECKED_FILES = (*FLIGHT_FILES, ERROR_SERIES)
#: The first bytes of a Rerun recording file.
_RRD_MAGIC = b"RRF"


def checksums_of(files: Mapping[str, bytes]) -> dict[str, str]:
    """{name: hex SHA-256} of in-memory files."""
    return {name: hashlib.sha256(blob).hexdigest() for name, blob in sorted(files.items())}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _folder(out: str | os.PathLike, row: Mapping) -> Path:
    return inside(out, row.get("directory"), f"{row.get('directory')}/row.json")


def verify_flight(out: str | os.PathLike, row: Mapping) -> str | None:
    """None when every file the row's checksums name exists with that checksum; else the
    problem, naming the file. (Paths resolved inside the store: OutsideStore otherwise.)"""
    folder = _folder(out, row)
    sums = row.get(CHECKSUMS_KEY)
    if not isinstance(sums, Mapping) or (row.get("flown") and "summary.json" not in sums):
        return f"{CHECKSUMS_KEY} in row.json is not a table of the flight's files"
    for name, expected in sorted(sums.items()):
        if name not in CHECKED_FILES:
            return f"row.json records a checksum of {name!r}, not a flight file"
        path = folder / name
        if not path.is_file():
            return f"{name} is missing"
        try:
            actual = _sha256(path)
        except OSError as exc:
            return f"{name} cannot be read ({exc.strerror or exc})"
        if actual != expected:
            return f"{name} does not match its checksum in row.json"
    return None


def _load_one(path: Path) -> None:
    name = path.name
    if name == "summary.json":
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or "status" not in data:
            raise ValueError("not a flight summary")
    elif name == "rollout.npz":
        import numpy as np

        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                z[key]  # every array read: a truncated member raises
    elif name == ERROR_SERIES:
        if not isinstance(json.loads(path.read_text()), dict):
            raise ValueError("not an error series")
    elif name == "recording.rrd":
        with open(path, "rb") as f:
            if f.read(len(_RRD_MAGIC)) != _RRD_MAGIC:
                raise ValueError("not a Rerun recording")


def load_check(out: str | os.PathLike, row: Mapping) -> str | None:
    """For a row without checksums: None when each flight file in its folder loads (and
    the summary, which a flown flight always has, is there); else the problem."""
    folder = _folder(out, row)
    if row.get("flown") and not (folder / "summary.json").is_file():
        return "summary.json is missing"
    for name in CHECKED_FILES:
        path = folder / name
        if not path.is_file():
            continue
        try:
            _load_one(path)
        except Exception as exc:  # any reader failure: the file is damaged
            return f"{name} cannot be loaded ({type(exc).__name__}: {exc})"
    return None


def adopt(out: str | os.PathLike, row: Mapping) -> dict:
    """Record the checksums of the flight files in its folder into its ``row.json`` (a row
    that passed :func:`load_check`); returns the row with them."""
    folder = _folder(out, row)
    sums = {name: _sha256(folder / name) for name in CHECKED_FILES
            if (folder / name).is_file()}
    updated = {**row, CHECKSUMS_KEY: sums}
    atomic_write(folder / "row.json", json.dumps(updated, default=json_default))
    return updated


__all__ = ["CHECKED_FILES", "CHECKSUMS_KEY", "adopt", "checksums_of", "load_check", "verify_flight"]
