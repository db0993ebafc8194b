"""The store's one resume rule: a flight is finished when its ``row.json`` exists (it got a
verdict; a flight that Ctrl-C stopped gets none), its files match the checksums the row
records (:mod:`~decm_mj.experiments.store.checksums`; a row written before checksums
existed: its files load, and it is given them) and it kept the files this invocation asks
for; finished flights are not flown again.

A flight whose ``row.json`` cannot be read, whose row names a folder outside the store, or
whose files are missing or changed is flown again, with one line (``log``) naming the
flight and the file; nothing outside the store is read or written through it."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence

from decm_mj.experiments.store.checksums import (
    CHECKSUMS_KEY,
    adopt,
    load_check,
    verify_flight,
)
from decm_mj.experiments.store.folders import ROW_FILE, flight_dir, flight_folder
from decm_mj.experiments.store.paths import OutsideStore, inside
from decm_mj.experiments.store.record_modes import ROLLOUT_ONLY, wants_recording

Log = Callable[[str], None]


def _ignore(_line: str) -> None:
    return None


def load_finished(out_dir: str | os.PathLike, address: str, log: Log = _ignore
                  ) -> dict | None:
    """The stored row of a finished flight (its ``row.json``, written last; one that got a
    verdict) whose folder is its own (``runs/<address[:16]>``), else None (with a line to
    ``log`` when a ``row.json`` exists but is unreadable or not this flight's)."""
    path = flight_dir(out_dir, address) / ROW_FILE
    if not path.is_file():
        return None
    name = f"{flight_folder(address)}/{ROW_FILE}"
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        log(f"flight {flight_folder(address)}: {ROW_FILE} cannot be read ({exc}); flying it "
            f"again")
        return None
    if not isinstance(row, dict) or row.get("flight") != address:
        log(f"flight {flight_folder(address)}: {ROW_FILE} is not this flight's row; flying it "
            f"again")
        return None
    if not row.get("flown"):
        return None
    if row.get("directory") != flight_folder(address):
        log(f"{name}: its directory {row.get('directory')!r} is not the flight's folder "
            f"{flight_folder(address)!r}; refused, flying it again")
        return None
    return row


def has_files_for(out_dir: str | os.PathLike, row: Mapping, record: str) -> bool:
    """Whether a finished flight kept the files ``record`` asks for: its recording (a
    RECORD_MODES value; "failed" asks for it when the flight did not end ok) or its
    rollout (ROLLOUT_ONLY). A finished flight without them flies again, to keep them."""
    if record == ROLLOUT_ONLY:
        folder = inside(out_dir, row.get("directory"), f"{row.get('directory')}/{ROW_FILE}")
        return (folder / "rollout.npz").is_file()
    return bool(row.get("recording")) or not wants_recording(record, row.get("status"),
                                                             row.get("error"))


def intact(out: str | os.PathLike, row: dict, log: Log = _ignore) -> dict | None:
    """The row if its files are intact (checked by checksum, or for a row without
    checksums by loading them, after which the row is given its checksums), else None
    with a line to ``log`` naming the flight and the file."""
    try:
        problem = (verify_flight(out, row) if CHECKSUMS_KEY in row
                   else load_check(out, row))
        if problem is None and CHECKSUMS_KEY not in row:
            row = adopt(out, row)
    except OutsideStore as exc:
        problem = str(exc)
    if problem is not None:
        log(f"flight {row.get('directory')}: {problem}; flying it again")
        return None
    return row


def finished_rows(out: str | os.PathLike, addresses: Sequence[str],
                  records: Sequence[str], log: Log = _ignore) -> dict[int, dict]:
    """{index: row} of the flights already finished in ``out`` with intact files and the
    files their record mode asks for (the rows without their checksums)."""
    rows = {}
    for i, address in enumerate(addresses):
        row = load_finished(out, address, log)
        if row is not None:
            row = intact(out, row, log)
        if row is not None and has_files_for(out, row, records[i]):
            rows[i] = {k: v for k, v in row.items() if k != CHECKSUMS_KEY} | {"index": i}
    return rows


__all__ = ["finished_rows", "has_files_for", "intact", "load_finished"]
